"""A small TOML writer for resolved configurations (tables, arrays of tables, scalars, arrays)."""

from __future__ import annotations

import json
from typing import Any


def _scalar(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return repr(float(v)) if isinstance(v, float) else str(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_scalar(x) for x in v) + "]"
    raise TypeError(f"cannot write {v!r} as TOML")


def dumps(data: dict[str, Any], _prefix: str = "") -> str:
    lines: list[str] = []
    tables: list[tuple[str, dict[str, Any]]] = []
    arrays: list[tuple[str, list[dict[str, Any]]]] = []
    for k, v in data.items():
        key = k if k.replace("_", "").replace("-", "").isalnum() else json.dumps(k)
        if isinstance(v, dict):
            tables.append((key, v))
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            arrays.append((key, v))
        elif v is not None:
            lines.append(f"{key} = {_scalar(v)}")
    out = "\n".join(lines)
    for key, t in tables:
        name = f"{_prefix}{key}"
        body = dumps(t, f"{name}.")
        out += f"\n\n[{name}]\n{body}" if body and not body.startswith("\n\n[") else f"\n\n[{name}]{body}"
    for key, arr in arrays:
        name = f"{_prefix}{key}"
        for item in arr:
            out += f"\n\n[[{name}]]\n{dumps(item, f'{name}.')}"
    return out.strip("\n") + "\n" if not _prefix else out
