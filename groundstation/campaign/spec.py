"""A campaign specification (TOML) and its expansion into runs, each a fully validated :class:`Config`.

A spec names a base scenario, an optional ``[base]`` table (a partial configuration merged over the
scenario, arrays of tables replace the scenario's), optional ``set = ["key=value", ...]`` overrides
(exactly ``--set``), a per-run ``timeout_s``, and ``[[axis]]`` tables whose Cartesian product is the
set of runs::

    name = "gain-region"
    scenario = "paper-experiment"
    timeout_s = 300.0
    set = ["flight.follow_time_s=20"]

    [[axis]]
    key = "control.kd"
    per = "control.kp"                              # the values are kD/kP: kd = value * kp
    grid = { start = 0.003, stop = 10.0, num = 8, log = true }

    [[axis]]
    key = "sim.terrain.segments[1].slope_deg"      # an index into an array of tables
    values = [0.0, 10.0, 20.0, 30.0]

    [[axis]]
    key = "sim.seed"
    random = { low = 0, high = 100000, n = 5, seed = 7 }   # seeded samples (integers for int keys)

    [[axis]]
    key = "sim.camera.latency_s"
    also = ["video.latency_s"]                       # further keys set to the same value
    values = [0.0, 0.1]

Every run's configuration is built with the same loader as ``--set`` (:func:`build_config`), so an
unknown key or an out-of-range value is a :class:`ConfigError` naming the key and the allowed range,
raised by :func:`expand` before anything runs.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from groundstation.config import Config, ConfigError, build_config, scenario_path, to_dict
from groundstation.config.root import read_toml
from groundstation.config.spec import apply_overrides, merge

_SPEC_KEYS = {"name", "description", "scenario", "base", "set", "timeout_s", "axis"}
_AXIS_KEYS = {"key", "values", "grid", "random", "per", "also"}
_PART = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)(?:\[(\d+)\])?$")


@dataclass(frozen=True)
class Axis:
    """One swept configuration key and its values (already expanded)."""

    key: str
    """dotted key, with ``[i]`` for an element of an array of tables"""
    values: tuple[Any, ...]
    per: str = ""
    """when set, the values are ratios: the key is set to value × (the run's value of ``per``)"""
    also: tuple[str, ...] = ()
    """further keys set to the same value (e.g. the true and the configured video latency)"""

    @property
    def column(self) -> str:
        """The result table's column of this axis' values (``control.kd/control.kp`` for a ratio)."""
        return f"{self.key}/{self.per}" if self.per else self.key


@dataclass(frozen=True)
class CampaignSpec:
    name: str
    scenario: str
    base: Mapping[str, Any]
    """the scenario's TOML merged with the spec's ``[base]`` and ``set`` (not yet validated)"""
    axes: tuple[Axis, ...]
    timeout_s: float
    source: str


@dataclass(frozen=True)
class RunPoint:
    """One run: its axis values, its validated configuration and the key of that configuration."""

    index: int
    params: Mapping[str, Any]
    """axis column → value"""
    cfg: Config
    key: str


def config_key(cfg: Config) -> str:
    """Hash of the run's full resolved configuration (what ``--resume`` compares)."""
    text = json.dumps(to_dict(cfg), sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:20]


def _split_key(key: str, where: str) -> list[tuple[str, int | None]]:
    parts = []
    for p in key.split("."):
        m = _PART.match(p)
        if not m:
            raise ConfigError(f"{where}: bad key {key!r} (dotted names, [i] for an array element)")
        parts.append((m.group(1), None if m.group(2) is None else int(m.group(2))))
    return parts


def _get(data: Mapping[str, Any], parts: list[tuple[str, int | None]]) -> Any:
    node: Any = data
    for name, idx in parts:
        if not isinstance(node, Mapping) or name not in node:
            return None
        node = node[name]
        if idx is not None:
            if not isinstance(node, list) or idx >= len(node):
                return None
            node = node[idx]
    return node


def set_key(data: dict[str, Any], key: str, value: Any, where: str) -> None:
    """Set ``key`` (dotted, ``name[i]`` for an array element) in the nested mapping ``data`` in
    place. An index past the scenario's array is an error; other keys are checked by the loader."""
    parts = _split_key(key, where)
    node: Any = data
    for i, (name, idx) in enumerate(parts):
        last = i == len(parts) - 1
        if idx is None:
            if last:
                node[name] = value
                return
            nxt = node.get(name)
            if not isinstance(nxt, dict):
                nxt = {}
                node[name] = nxt
            node = nxt
            continue
        arr = node.get(name)
        if not isinstance(arr, list) or idx >= len(arr):
            have = len(arr) if isinstance(arr, list) else 0
            raise ConfigError(f"{where}: {key!r}: no element {idx} in '{name}' (the base has {have})")
        if last:
            arr[idx] = value
            return
        arr[idx] = dict(arr[idx])
        node = arr[idx]


def _deep(data: Any) -> Any:
    if isinstance(data, Mapping):
        return {k: _deep(v) for k, v in data.items()}
    if isinstance(data, list):
        return [_deep(v) for v in data]
    return data


def _axis_values(raw: Mapping[str, Any], where: str) -> tuple[Any, ...]:
    kinds = [k for k in ("values", "grid", "random") if k in raw]
    if len(kinds) != 1:
        raise ConfigError(f"{where}: give exactly one of values, grid or random")
    kind = kinds[0]
    body = raw[kind]
    if kind == "values":
        if not isinstance(body, list) or not body:
            raise ConfigError(f"{where}.values: a non-empty array")
        return tuple(body)
    if not isinstance(body, Mapping):
        raise ConfigError(f"{where}.{kind}: an inline table")
    allowed = {"grid": {"start", "stop", "num", "log"}, "random": {"low", "high", "n", "seed", "log"}}[kind]
    unknown = set(body) - allowed
    if unknown:
        raise ConfigError(f"{where}.{kind}: unknown key {sorted(unknown)[0]!r} (known: {sorted(allowed)})")
    try:
        log = bool(body.get("log", False))
        if kind == "grid":
            a, b, n = float(body["start"]), float(body["stop"]), int(body["num"])
            if n < 1:
                raise ConfigError(f"{where}.grid.num: at least 1")
            if log and (a <= 0 or b <= 0):
                raise ConfigError(f"{where}.grid: log needs start, stop > 0")
            vals = np.geomspace(a, b, n) if log else np.linspace(a, b, n)
            return tuple(float(v) for v in vals)
        lo, hi, n, seed = body["low"], body["high"], int(body["n"]), int(body["seed"])
    except KeyError as exc:
        raise ConfigError(f"{where}.{kind}: missing {exc.args[0]!r}") from None
    if n < 1 or not hi > lo:
        raise ConfigError(f"{where}.random: n >= 1 and high > low")
    rng = np.random.default_rng(seed)
    if isinstance(lo, int) and isinstance(hi, int) and not log:
        return tuple(int(v) for v in rng.integers(lo, hi, size=n, endpoint=True))
    if log:
        if lo <= 0:
            raise ConfigError(f"{where}.random: log needs low > 0")
        return tuple(float(v) for v in np.exp(rng.uniform(math.log(lo), math.log(hi), size=n)))
    return tuple(float(v) for v in rng.uniform(float(lo), float(hi), size=n))


def parse_spec(raw: Mapping[str, Any], *, source: str = "<spec>", overrides: Sequence[str] = (),
               name: str = "") -> CampaignSpec:
    """A :class:`CampaignSpec` from a parsed spec; ``overrides`` are ``--set`` strings on top."""
    unknown = set(raw) - _SPEC_KEYS
    if unknown:
        raise ConfigError(f"{source}: unknown key {sorted(unknown)[0]!r} (known: {sorted(_SPEC_KEYS)})")
    if "scenario" not in raw:
        raise ConfigError(f"{source}: missing key 'scenario'")
    scen = scenario_path(str(raw["scenario"]))
    data = merge(read_toml(scen), raw.get("base", {}))
    sets = raw.get("set", [])
    if not isinstance(sets, list) or not all(isinstance(s, str) for s in sets):
        raise ConfigError(f"{source}: set must be an array of 'key=value' strings")
    data = apply_overrides(Config, data, [*sets, *overrides])
    timeout = raw.get("timeout_s", 600.0)
    if isinstance(timeout, bool) or not isinstance(timeout, int | float) or not timeout > 0:
        raise ConfigError(f"{source}: timeout_s = {timeout!r} must be a number > 0 (seconds per run)")
    axes = []
    raw_axes = raw.get("axis", [])
    if not isinstance(raw_axes, list):
        raise ConfigError(f"{source}: axis must be an array of tables ([[axis]])")
    for i, a in enumerate(raw_axes):
        where = f"{source}: axis[{i}]"
        if not isinstance(a, Mapping) or "key" not in a:
            raise ConfigError(f"{where}: a table with a key")
        bad = set(a) - _AXIS_KEYS
        if bad:
            raise ConfigError(f"{where}: unknown key {sorted(bad)[0]!r} (known: {sorted(_AXIS_KEYS)})")
        also = a.get("also", [])
        if not isinstance(also, list) or not all(isinstance(k, str) for k in also):
            raise ConfigError(f"{where}: also must be an array of keys")
        for k in (str(a["key"]), *also):
            _split_key(k, where)
        axes.append(Axis(str(a["key"]), _axis_values(a, where), str(a.get("per", "")), tuple(also)))
    cols = [ax.column for ax in axes]
    if len(set(cols)) != len(cols):
        raise ConfigError(f"{source}: an axis is given twice")
    cname = str(raw.get("name") or name or Path(source).stem)
    return CampaignSpec(cname, scen.stem, data, tuple(axes), float(timeout), source)


def load_spec(path: str | Path, overrides: Sequence[str] = ()) -> CampaignSpec:
    p = Path(path)
    return parse_spec(read_toml(p), source=str(p), overrides=overrides, name=p.stem)


def _point_config(spec: CampaignSpec, combo: Sequence[Any], where: str) -> Config:
    data = _deep(spec.base)
    for ax, v in zip(spec.axes, combo, strict=True):
        if not ax.per:
            for k in (ax.key, *ax.also):
                set_key(data, k, v, where)
    ratios = [(ax, v) for ax, v in zip(spec.axes, combo, strict=True) if ax.per]
    if ratios:
        plain: dict[str, Any] | None = None
        for ax, v in ratios:
            ref = _get(data, _split_key(ax.per, where))
            if ref is None:  # not given: the default
                plain = plain or to_dict(build_config(data, source=where))
                ref = _get(plain, _split_key(ax.per, where))
            if isinstance(ref, bool) or not isinstance(ref, int | float):
                raise ConfigError(f"{where}: {ax.per!r} (per of {ax.key!r}) is not a number")
            for k in (ax.key, *ax.also):
                set_key(data, k, float(v) * float(ref), where)
    return build_config(data, source=where)


def expand(spec: CampaignSpec) -> list[RunPoint]:
    """Every run of the campaign (the Cartesian product of the axes), each configuration built and
    validated; the first invalid one raises :class:`ConfigError` naming the run's values."""
    out = []
    for i, combo in enumerate(itertools.product(*(ax.values for ax in spec.axes))):
        params = {ax.column: v for ax, v in zip(spec.axes, combo, strict=True)}
        where = f"{spec.source} (run {i}: {', '.join(f'{k}={v!r}' for k, v in params.items()) or 'base'})"
        cfg = _point_config(spec, combo, where)
        out.append(RunPoint(i, params, cfg, config_key(cfg)))
    return out
