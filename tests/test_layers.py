"""The dependency rule (STYLE.md "Layers"): a lower layer never imports a higher one.

core < config, ports < drivers < app < web < cli (the CLI's subcommands live in
groundstation/app/cmd_*.py and count as the CLI layer). The core also stays pure: no sockets, threads,
files, environment or clock reads.
"""

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

LAYERS = {
    "groundstation.core": 0,
    "groundstation.config": 1,
    "groundstation.ports": 1,
    "drivers": 2,
    "groundstation.app": 3,
    "web": 4,
    "groundstation.cli": 5,
}
FORBIDDEN_IN_CORE = {
    "socket",
    "threading",
    "subprocess",
    "os",
    "time",
    "logging.handlers",
    "asyncio",
    "pymavlink",
    "mavsdk",
    "viser",
    "http",
    "urllib",
    "pathlib",
}


def _layer_of(module: str) -> int | None:
    if module.startswith("groundstation.app.cmd_"):
        return LAYERS["groundstation.cli"]  # the subcommands are the CLI layer
    best = None
    for prefix, level in LAYERS.items():
        if module == prefix or module.startswith(prefix + "."):
            if best is None or len(prefix) > len(best[0]):
                best = (prefix, level)
    return None if best is None else best[1]


def _imports(path: Path) -> list[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.append(node.module)
    return out


def _modules():
    for pkg in ("groundstation", "drivers", "web"):
        for path in sorted((ROOT / pkg).rglob("*.py")):
            rel = path.relative_to(ROOT).with_suffix("")
            parts = list(rel.parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            yield ".".join(parts), path


def test_no_upward_imports():
    violations = []
    for mod, path in _modules():
        own = _layer_of(mod)
        if own is None:
            continue
        for imp in _imports(path):
            target = _layer_of(imp)
            if target is not None and target > own:
                violations.append(f"{mod} (layer {own}) imports {imp} (layer {target})")
    assert not violations, "\n".join(violations)


def test_core_is_pure():
    problems = []
    for mod, path in _modules():
        if not mod.startswith("groundstation.core"):
            continue
        for imp in _imports(path):
            if imp.split(".")[0] in FORBIDDEN_IN_CORE or imp in FORBIDDEN_IN_CORE:
                problems.append(f"{mod} imports {imp}")
        src = path.read_text()
        for pat in (r"\bopen\(", r"time\.time\(", r"time\.monotonic\(", r"os\.environ"):
            if re.search(pat, src):
                problems.append(f"{mod} uses {pat}")
    assert not problems, "\n".join(problems)


def test_core_does_not_import_drivers_web_or_app():
    for mod, path in _modules():
        if mod.startswith("groundstation.core"):
            for imp in _imports(path):
                assert not imp.startswith(("drivers", "web", "groundstation.app", "groundstation.cli")), (
                    mod,
                    imp,
                )
