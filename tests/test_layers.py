"""The dependency rule (STYLE.md "Layers"), enforced on the imports, not on file names.

Each package may import only the packages listed for it: the pure core nothing of ours; the flight
loop and the logs neither drivers, nor the dashboard, nor the CLI; the dashboard no driver; only the
CLI composes them all. The core also stays pure: no sockets, threads, files, environment or clock
reads.
"""

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CORE = "groundstation.core"
CONFIG = "groundstation.config"
PORTS = "groundstation.ports"
FLIGHT = "groundstation.flight"
LOGS = "groundstation.logs"
CLI = "groundstation.cli"
CAMPAIGN = "groundstation.campaign"
DRIVERS = "drivers"
WEB = "web"
PACKAGES = (CORE, CONFIG, PORTS, FLIGHT, LOGS, CAMPAIGN, CLI, DRIVERS, WEB)

#: package -> the packages of ours it may import (besides itself)
ALLOWED = {
    CORE: set(),
    CONFIG: {CORE},
    PORTS: {CORE, CONFIG},
    DRIVERS: {CORE, CONFIG, PORTS},
    FLIGHT: {CORE, CONFIG, PORTS},
    LOGS: {CORE, CONFIG, PORTS, FLIGHT},
    WEB: {CORE, CONFIG, PORTS, FLIGHT},
    # campaigns expand configurations and tabulate reports; the flight function comes from the CLI
    CAMPAIGN: {CORE, CONFIG},
    CLI: {CORE, CONFIG, PORTS, FLIGHT, LOGS, CAMPAIGN, DRIVERS, WEB},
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


def _package_of(module: str) -> str | None:
    for pkg in PACKAGES:
        if module == pkg or module.startswith(pkg + "."):
            return pkg
    return None


def _imports(path: Path) -> list[str]:
    """Every absolute import, including those inside functions and ``if TYPE_CHECKING:``."""
    tree = ast.parse(path.read_text(), filename=str(path))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.append(node.module)
            out += [f"{node.module}.{a.name}" for a in node.names if node.module == "groundstation"]
    return out


def _modules():
    for top in ("groundstation", "drivers", "web"):
        for path in sorted((ROOT / top).rglob("*.py")):
            rel = path.relative_to(ROOT).with_suffix("")
            parts = list(rel.parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            yield ".".join(parts), path


def test_every_module_belongs_to_a_layer():
    stray = [mod for mod, _ in _modules() if mod != "groundstation" and _package_of(mod) is None]
    assert not stray, f"modules outside the layered packages: {stray}"


def test_imports_follow_the_layers():
    violations = []
    for mod, path in _modules():
        own = _package_of(mod)
        if own is None:
            continue
        for imp in _imports(path):
            target = _package_of(imp)
            if target is not None and target != own and target not in ALLOWED[own]:
                violations.append(f"{mod} imports {imp}")
    assert not violations, "\n".join(violations)


def test_the_rule_catches_a_violation(tmp_path):
    """The checker itself: a flight module importing a driver is reported."""
    bad = tmp_path / "bad.py"
    bad.write_text("def f():\n    from drivers.sim.terrain import Terrain\n    return Terrain\n")
    assert "drivers.sim.terrain" in _imports(bad)
    assert _package_of("drivers.sim.terrain") not in ALLOWED[FLIGHT]


def test_campaign_may_not_fly():
    """The campaign package runs flights only through the function the CLI hands it."""
    assert not ALLOWED[CAMPAIGN] & {DRIVERS, WEB, CLI, FLIGHT}
    assert CAMPAIGN in ALLOWED[CLI]


def test_core_is_pure():
    problems = []
    for mod, path in _modules():
        if _package_of(mod) != CORE:
            continue
        for imp in _imports(path):
            if imp.split(".")[0] in FORBIDDEN_IN_CORE or imp in FORBIDDEN_IN_CORE:
                problems.append(f"{mod} imports {imp}")
        src = path.read_text()
        for pat in (r"\bopen\(", r"time\.time\(", r"time\.monotonic\(", r"os\.environ"):
            if re.search(pat, src):
                problems.append(f"{mod} uses {pat}")
    assert not problems, "\n".join(problems)
