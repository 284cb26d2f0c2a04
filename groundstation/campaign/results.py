"""The result table of a campaign: one row per run, in Parquet (pyarrow) under the output folder.

Each finished run is written at once as its own file ``runs/<key>.parquet`` (written to a temporary
name, then renamed), so an interrupt loses at most the runs in flight; :meth:`ResultStore.consolidate`
gathers them into ``results.parquet``. ``key`` is the hash of the run's full configuration
(:func:`~groundstation.campaign.spec.config_key`): a run whose key has a row is done.

Columns: ``key``, ``index``, ``campaign``, ``scenario``; the axis values under their spec names
(``control.kd/control.kp``, ``sim.seed``, ...); figures read from every run's configuration whatever
the axes (``kp``, ``kd``, ``kd_over_kp``, ``slope_deg``, ``theta0_deg``, ``slope_uncertainty_deg``,
``video_latency_s``, ``imu_rate_hz``, ``seed``); the report's figures (``exit_reason``, ``collided``,
``min_clearance_m``, ``d_final_rel_error``, ``settle_time_s``, ...); ``outcome``
(:mod:`~groundstation.campaign.outcome`); ``wall_s``; ``error`` (empty unless the run raised or
timed out); ``worker``; and the full ``config_json`` and ``report_json``.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from groundstation.campaign.outcome import classify
from groundstation.campaign.spec import RunPoint
from groundstation.config import Config, to_dict

#: report figures copied into a row, with their Arrow types
REPORT_FIELDS: dict[str, pa.DataType] = {
    "exit_reason": pa.string(),
    "collided": pa.bool_(),
    "min_clearance_m": pa.float64(),
    "min_clearance_following_m": pa.float64(),
    "d_star_m": pa.float64(),
    "d_final_mean_m": pa.float64(),
    "d_final_rel_error": pa.float64(),
    "d_rms_error_m": pa.float64(),
    "settle_time_s": pa.float64(),
    "window_tilt_deg": pa.float64(),
    "following_s": pa.float64(),
    "frames_processed": pa.int64(),
    "frames_dropped": pa.int64(),
    "loop_ms_p50": pa.float64(),
    "loop_ms_p99": pa.float64(),
}
CONFIG_FIELDS: dict[str, pa.DataType] = {
    "kp": pa.float64(),
    "kd": pa.float64(),
    "kd_over_kp": pa.float64(),
    "slope_deg": pa.float64(),
    "theta0_deg": pa.float64(),
    "slope_uncertainty_deg": pa.float64(),
    "video_latency_s": pa.float64(),
    "imu_rate_hz": pa.float64(),
    "seed": pa.int64(),
}
RUN_FIELDS: dict[str, pa.DataType] = {
    "key": pa.string(),
    "index": pa.int64(),
    "campaign": pa.string(),
    "scenario": pa.string(),
    "outcome": pa.string(),
    "failsafes": pa.int64(),
    "failsafe_kinds": pa.string(),
    "collision_phase": pa.string(),
    "wall_s": pa.float64(),
    "error": pa.string(),
    "worker": pa.string(),
    "config_json": pa.string(),
    "report_json": pa.string(),
}


def config_figures(cfg: Config) -> dict[str, Any]:
    """The figures of a run's configuration every row has, whatever the campaign's axes."""
    slopes = [math.degrees(math.atan(s.slope)) for s in cfg.sim.terrain.segments]
    steepest = max(slopes, key=abs) if slopes else 0.0
    return {
        "kp": cfg.control.kp,
        "kd": cfg.control.kd,
        "kd_over_kp": cfg.control.kd / cfg.control.kp,
        "slope_deg": steepest,
        "theta0_deg": cfg.window.theta0_deg,
        "slope_uncertainty_deg": cfg.control.slope_uncertainty_deg,
        "video_latency_s": cfg.sim.camera.latency_s,
        "imu_rate_hz": cfg.link.imu_rate_hz,
        "seed": cfg.sim.seed,
    }


def collision_phase(report: Mapping[str, Any]) -> str:
    """The flight state (``following``, ``landing``, ...) the vehicle was in when it hit the
    terrain; empty without a collision."""
    hit = report.get("collision")
    if not isinstance(hit, Mapping) or hit.get("t_s") is None:
        return ""
    state = ""
    for tr in report.get("transitions") or []:
        if float(tr["t_s"]) <= float(hit["t_s"]):
            state = str(tr["to"]).lower()
    return state


def make_row(point: RunPoint, campaign: str, report: Mapping[str, Any] | None, *, wall_s: float,
             error: str = "", worker: str = "") -> dict[str, Any]:
    """A result row: the run's parameters and, from its report, the figures (None when it failed)."""
    rep = dict(report or {})
    row: dict[str, Any] = {
        "key": point.key,
        "index": point.index,
        "campaign": campaign,
        "scenario": point.cfg.name,
        **{k: v for k, v in point.params.items()},
        **config_figures(point.cfg),
        **{k: rep.get(k) for k in REPORT_FIELDS},
        "failsafes": len(rep.get("failsafes") or []) if report is not None else None,
        "failsafe_kinds": ",".join(f"{f['kind']}->{f['action']}" for f in rep.get("failsafes") or []),
        "collision_phase": collision_phase(rep),
        "wall_s": float(wall_s),
        "error": error,
        "worker": worker,
        "config_json": json.dumps(to_dict(point.cfg, secrets=False), default=str),
        "report_json": json.dumps(rep, default=str) if report is not None else "",
    }
    row["outcome"] = classify(row)
    return row


def reclassify(rows: Iterable[dict[str, Any]]) -> list[dict[str, Any]]:
    """The rows with their outcome decided again by the current rules (from the stored figures and
    report; rows written before ``collision_phase`` existed get it from their report)."""
    out = []
    for r in rows:
        r = dict(r)
        if r.get("collision_phase") is None and r.get("report_json"):
            r["collision_phase"] = collision_phase(json.loads(r["report_json"]))
        r["outcome"] = classify(r)
        out.append(r)
    return out


def _schema(row: Mapping[str, Any]) -> pa.Schema:
    fields = []
    known = {**RUN_FIELDS, **CONFIG_FIELDS, **REPORT_FIELDS}
    for k, v in row.items():
        if k in known:
            tp = known[k]
        elif isinstance(v, bool):
            tp = pa.bool_()
        elif isinstance(v, int):
            tp = pa.int64()
        elif isinstance(v, float):
            tp = pa.float64()
        else:
            tp = pa.string()
        fields.append(pa.field(k, tp))
    return pa.schema(fields)


def _coerce(row: Mapping[str, Any], schema: pa.Schema) -> dict[str, list[Any]]:
    out = {}
    for f in schema:
        v = row[f.name]
        if v is not None and pa.types.is_string(f.type) and not isinstance(v, str):
            v = str(v)
        out[f.name] = [v]
    return out


class ResultStore:
    """The rows of one campaign under ``out`` (see the module docstring)."""

    def __init__(self, out: Path) -> None:
        self.out = Path(out)
        self.runs = self.out / "runs"
        self.runs.mkdir(parents=True, exist_ok=True)

    @property
    def results_path(self) -> Path:
        return self.out / "results.parquet"

    def done_keys(self) -> set[str]:
        keys = {p.stem for p in self.runs.glob("*.parquet")}
        if self.results_path.exists():
            keys |= set(pq.read_table(self.results_path, columns=["key"]).column("key").to_pylist())
        return keys

    def write(self, row: Mapping[str, Any]) -> Path:
        """Write one row now, atomically (a temporary file renamed into place)."""
        schema = _schema(row)
        table = pa.table(_coerce(row, schema), schema=schema)
        path = self.runs / f"{row['key']}.parquet"
        tmp = path.with_name(f".{path.name}.tmp")
        pq.write_table(table, tmp)
        os.replace(tmp, path)
        return path

    def read(self) -> pa.Table:
        """Every row (``results.parquet`` and the per-run files; a key once)."""
        return read_results(self.out)

    def consolidate(self) -> Path | None:
        """Write ``results.parquet`` with every row, sorted by run index; None when there is none."""
        table = self.read()
        if table.num_rows == 0:
            return None
        table = table.sort_by("index")
        tmp = self.results_path.with_name(".results.parquet.tmp")
        pq.write_table(table, tmp)
        os.replace(tmp, self.results_path)
        return self.results_path


def _tables(paths: Iterable[Path]) -> list[pa.Table]:
    return [pq.read_table(p) for p in paths]


def read_results(out: Path) -> pa.Table:
    """All rows of the campaign folder ``out``, newest row per key (a per-run file over the
    consolidated table)."""
    out = Path(out)
    parts = _tables(sorted((out / "runs").glob("*.parquet"))) if (out / "runs").exists() else []
    if (out / "results.parquet").exists():
        parts.insert(0, pq.read_table(out / "results.parquet"))
    if not parts:
        return pa.table({k: pa.array([], t) for k, t in RUN_FIELDS.items()})
    table = pa.concat_tables(parts, promote_options="permissive")
    keys = table.column("key").to_pylist()
    last = {k: i for i, k in enumerate(keys)}
    return table.take(sorted(last.values()))
