"""Typed, validated configuration: TOML tables into frozen dataclasses.

A section is a frozen dataclass whose fields are declared with :func:`param` (default, allowed range or
choices, unit, doc). :func:`from_dict` builds it from a parsed TOML mapping and rejects unknown keys,
wrong types and out-of-range values with a :class:`ConfigError` that names the file, the dotted key and
the allowed range. :func:`apply_overrides` applies ``--set dotted.key=value`` strings.
"""

from __future__ import annotations

import dataclasses
import enum
import math
import tomllib
import types
import typing
from collections.abc import Mapping, Sequence
from typing import Any, TypeVar

T = TypeVar("T")


class ConfigError(ValueError):
    """A configuration value is missing, unknown, of the wrong type or out of range."""


def param(
    default: Any = dataclasses.MISSING,
    *,
    lo: float | None = None,
    hi: float | None = None,
    choices: Sequence[Any] | None = None,
    unit: str = "",
    doc: str = "",
    lo_open: bool = False,
    hi_open: bool = False,
    secret: bool = False,
) -> Any:
    """A config field with its allowed range (``lo``/``hi``, closed unless ``*_open``) or choices.
    ``secret``: never written out (logs, reports); see :func:`is_secret`."""
    meta = {
        "secret": secret,
        "lo": lo,
        "hi": hi,
        "choices": tuple(choices) if choices else None,
        "unit": unit,
        "doc": doc,
        "lo_open": lo_open,
        "hi_open": hi_open,
    }
    if isinstance(default, list | dict):
        raise TypeError("use tuples for sequence defaults")
    if dataclasses.is_dataclass(default) and not isinstance(default, type):
        return dataclasses.field(default_factory=lambda: default, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def _range_text(meta: Mapping[str, Any]) -> str:
    if meta.get("choices"):
        return "one of " + ", ".join(
            repr(c.value if isinstance(c, enum.Enum) else c) for c in meta["choices"]
        )
    lo, hi = meta.get("lo"), meta.get("hi")
    left = "(" if meta.get("lo_open") else "["
    right = ")" if meta.get("hi_open") else "]"
    return f"{left}{'-inf' if lo is None else lo}, {'inf' if hi is None else hi}{right}"


def _check_range(value: Any, meta: Mapping[str, Any], where: str) -> None:
    choices = meta.get("choices")
    if choices and value not in choices:
        raise ConfigError(f"{where} = {value!r}: allowed {_range_text(meta)}")
    if isinstance(value, bool) or not isinstance(value, int | float):
        return
    lo, hi = meta.get("lo"), meta.get("hi")
    bad = (lo is not None and (value < lo or (meta.get("lo_open") and value == lo))) or (
        hi is not None and (value > hi or (meta.get("hi_open") and value == hi))
    )
    if bad:
        unit = f" {meta['unit']}" if meta.get("unit") else ""
        raise ConfigError(f"{where} = {value!r} is out of range: allowed {_range_text(meta)}{unit}")


def _strip_optional(tp: Any) -> tuple[Any, bool]:
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(args) == 1 and len(typing.get_args(tp)) == 2:
            return args[0], True
    return tp, False


def _convert(tp: Any, value: Any, where: str, source: str) -> Any:
    tp, optional = _strip_optional(tp)
    if value is None:
        if optional:
            return None
        raise ConfigError(f"{source}: {where} must not be empty")
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, Mapping):
            raise ConfigError(f"{source}: {where} must be a table, got {value!r}")
        return from_dict(typing.cast(type, tp), value, source=source, prefix=f"{where}.")
    origin = typing.get_origin(tp)
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{source}: {where} must be an array, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], v, f"{where}[{i}]", source) for i, v in enumerate(value))
        if len(args) != len(value):
            raise ConfigError(f"{source}: {where} must have {len(args)} elements, got {len(value)}")
        return tuple(
            _convert(a, v, f"{where}[{i}]", source) for i, (a, v) in enumerate(zip(args, value, strict=True))
        )
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        try:
            return tp(value)
        except ValueError:
            allowed = ", ".join(repr(m.value) for m in tp)
            raise ConfigError(f"{source}: {where} = {value!r}: allowed one of {allowed}") from None
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{source}: {where} must be true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                return int(value)
            raise ConfigError(f"{source}: {where} must be an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{source}: {where} must be a number, got {value!r}")
        if not math.isfinite(value):
            raise ConfigError(f"{source}: {where} must be finite, got {value!r}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{source}: {where} must be a string, got {value!r}")
        return value
    raise TypeError(f"unsupported config type {tp!r} at {where}")


def from_dict(cls: type[T], data: Mapping[str, Any], *, source: str = "<config>", prefix: str = "") -> T:
    """Build the dataclass ``cls`` from ``data``; every problem is a :class:`ConfigError`."""
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = [k for k in data if k not in fields]
    if unknown:
        known = ", ".join(sorted(fields))
        raise ConfigError(f"{source}: unknown key '{prefix}{unknown[0]}' (known keys: {known})")
    kwargs: dict[str, Any] = {}
    for name, f in fields.items():
        where = f"{prefix}{name}"
        if name not in data:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise ConfigError(f"{source}: missing key '{where}'")
            continue
        value = _convert(hints[name], data[name], where, source)
        _check_range(value, f.metadata, f"{source}: {where}")
        kwargs[name] = value
    try:
        return cls(**kwargs)
    except (ValueError, TypeError) as exc:
        if isinstance(exc, ConfigError):
            raise
        raise ConfigError(f"{source}: {prefix.rstrip('.') or cls.__name__}: {exc}") from None


def validate(obj: Any, *, source: str = "<config>", prefix: str = "") -> None:
    """Check the ranges of an already built config (e.g. defaults), recursively."""
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        where = f"{prefix}{f.name}"
        if dataclasses.is_dataclass(v):
            validate(v, source=source, prefix=f"{where}.")
        elif isinstance(v, tuple) and v and dataclasses.is_dataclass(v[0]):
            for i, item in enumerate(v):
                validate(item, source=source, prefix=f"{where}[{i}].")
        else:
            _check_range(v, f.metadata, f"{source}: {where}")


_SECRET_NAMES = ("token", "password", "secret", "signing_key", "key_hex", "passphrase")


def is_secret(f: dataclasses.Field[Any]) -> bool:
    """A field declared ``secret=True``, or named like one (``token``, ``*_token``, ``password``,
    ``signing_key*``, ...), but not a path to one (``*_file``, ``*_path``: the path is not secret)."""
    if f.metadata.get("secret"):
        return True
    name = f.name.lower()
    if name.endswith(("_file", "_path")):
        return False
    return name.startswith("signing_key") or any(name == s or name.endswith("_" + s) for s in _SECRET_NAMES)


def to_dict(obj: Any, *, secrets: bool = True) -> Any:
    """Plain TOML-compatible structure of a config (enums by value, tuples as lists).
    ``secrets=False`` leaves the secret fields out (what logs and reports write; loading it back gives
    their defaults, so a secret has to be given again)."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {
            f.name: to_dict(getattr(obj, f.name), secrets=secrets)
            for f in dataclasses.fields(obj)
            if getattr(obj, f.name) is not None and (secrets or not is_secret(f))
        }
    if isinstance(obj, enum.Enum):
        return obj.value
    if isinstance(obj, tuple | list):
        return [to_dict(v, secrets=secrets) for v in obj]
    return obj


def secret_keys(obj: Any, prefix: str = "") -> list[str]:
    """Dotted names of the secret fields of a config that hold a value (what ``to_dict(obj,
    secrets=False)`` leaves out)."""
    out: list[str] = []
    if not (dataclasses.is_dataclass(obj) and not isinstance(obj, type)):
        return out
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if dataclasses.is_dataclass(v) and not isinstance(v, type):
            out += secret_keys(v, f"{prefix}{f.name}.")
        elif is_secret(f) and v not in (None, "", b""):
            out.append(f"{prefix}{f.name}")
    return out


def parse_override(text: str) -> tuple[list[str], Any]:
    """``"a.b.c=1.5"`` → (["a", "b", "c"], 1.5). The value is read as a TOML value when it parses
    as one (numbers, booleans, arrays, quoted strings), else taken as a bare string."""
    if "=" not in text:
        raise ConfigError(f"--set {text!r}: expected dotted.key=value")
    key, raw = text.split("=", 1)
    key = key.strip()
    if not key or any(not part for part in key.split(".")):
        raise ConfigError(f"--set {text!r}: empty key")
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()
    return key.split("."), value


def _schema_has(cls: Any, path: list[str]) -> bool:
    for i, part in enumerate(path):
        if not dataclasses.is_dataclass(cls):
            return False
        hints = typing.get_type_hints(cls)
        if part not in hints:
            return False
        tp, _ = _strip_optional(hints[part])
        if i < len(path) - 1:
            cls = tp
    return True


def apply_overrides(cls: type, data: Mapping[str, Any], overrides: Sequence[str]) -> dict[str, Any]:
    """A copy of ``data`` with ``--set`` overrides applied; a key unknown to ``cls`` is an error."""
    out: dict[str, Any] = _deep_copy(data)
    for text in overrides:
        path, value = parse_override(text)
        if not _schema_has(cls, path):
            raise ConfigError(f"--set {text!r}: unknown key '{'.'.join(path)}'")
        node = out
        for part in path[:-1]:
            nxt = node.get(part)
            if not isinstance(nxt, dict):
                nxt = {}
                node[part] = nxt
            node = nxt
        node[path[-1]] = value
    return out


def _deep_copy(data: Mapping[str, Any]) -> dict[str, Any]:
    return {k: _deep_copy(v) if isinstance(v, Mapping) else v for k, v in data.items()}


def merge(base: Mapping[str, Any], top: Mapping[str, Any]) -> dict[str, Any]:
    """Deep merge of two mappings (tables merge, other values from ``top`` win)."""
    out = _deep_copy(base)
    for k, v in top.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), Mapping):
            out[k] = merge(out[k], v)
        else:
            out[k] = _deep_copy(v) if isinstance(v, Mapping) else v
    return out


def is_secret_key(cls: type, dotted: str) -> bool:
    """Whether the dotted key (``web.token``) of the config dataclass ``cls`` names a secret field
    (e.g. to keep a ``--set`` of it out of a child process's argv)."""
    parts = dotted.strip().split(".")
    for i, name in enumerate(parts):
        fields = {f.name: f for f in dataclasses.fields(cls)} if dataclasses.is_dataclass(cls) else {}
        f = fields.get(name)
        if f is None:
            return False
        if i == len(parts) - 1:
            return is_secret(f)
        tp, _ = _strip_optional(typing.get_type_hints(cls)[name])
        cls = tp
    return False
