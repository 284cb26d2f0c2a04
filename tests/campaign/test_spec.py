"""Campaign specs, their refusal before anything runs, the result table and the outcome map
(no flights: the rows here are built from stored report figures)."""

from __future__ import annotations

import math
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from groundstation.campaign import (
    ResultStore,
    classify,
    config_key,
    disagreements,
    expand,
    make_row,
    parse_spec,
    read_results,
)
from groundstation.cli.main import main
from groundstation.config import ConfigError

ROOT = Path(__file__).resolve().parents[2]


def _spec(tmp_path: Path, body: str) -> Path:
    p = tmp_path / "spec.toml"
    p.write_text('scenario = "paper-experiment"\n' + body)
    return p


def test_axes_expand_to_their_product_with_ratios_indices_and_seeded_samples():
    raw = {"scenario": "paper-experiment",
           "axis": [{"key": "control.kd", "per": "control.kp", "values": [0.1, 1.0]},
                    {"key": "sim.terrain.segments[1].slope_pct",
                     "grid": {"start": 0.0, "stop": 50.0, "num": 3}},
                    {"key": "sim.seed", "random": {"low": 0, "high": 1000, "n": 2, "seed": 7}}]}
    pts = expand(parse_spec(raw))
    assert len(pts) == 2 * 3 * 2
    assert len({p.key for p in pts}) == len(pts)  # the key is the whole configuration
    p = pts[-1]
    assert p.cfg.control.kd == pytest.approx(1.0 * p.cfg.control.kp)
    assert p.cfg.sim.terrain.segments[1].slope_pct == 50.0
    assert [q.cfg.sim.seed for q in pts[:2]] == [q.cfg.sim.seed for q in expand(parse_spec(raw))[:2]]
    assert p.params["control.kd/control.kp"] == 1.0
    assert config_key(p.cfg) == p.key


@pytest.mark.parametrize(("axis", "message"), [
    ('key = "control.kdd"\nvalues = [1.0]', "unknown key 'control.kdd'"),
    ('key = "control.kd"\nvalues = [1.0, -1.0]', "control.kd = -1.0 is out of range"),
    ('key = "link.imu_rate_hz"\nvalues = [15.0, 1000.0]', "link.imu_rate_hz = 1000.0 is out of range"),
    ('key = "sim.terrain.segments[7].slope_pct"\nvalues = [1.0]', "no element 7"),
])
def test_a_bad_axis_is_refused_before_anything_runs(tmp_path, capsys, axis, message):
    spec = _spec(tmp_path, f"[[axis]]\n{axis}\n")
    out = tmp_path / "out"
    assert main(["campaign", str(spec), "--out", str(out), "--workers", "1"]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()  # no cluster, no result folder


def test_a_bad_set_is_refused_as_set_refuses_it(tmp_path, capsys):
    spec = _spec(tmp_path, '[[axis]]\nkey = "sim.seed"\nvalues = [1]\n')
    assert main(["campaign", str(spec), "--out", str(tmp_path / "o"), "--set", "control.nope=1"]) == 2
    assert "--set 'control.nope=1': unknown key 'control.nope'" in capsys.readouterr().err
    assert main(["campaign", str(spec), "--out", str(tmp_path / "o"), "--workers", "0"]) == 2
    assert "--workers: at least 1" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
    with pytest.raises(ConfigError, match="unknown key 'axes'"):
        parse_spec({"scenario": "flat", "axes": []})


def test_the_shipped_campaigns():
    from groundstation.campaign import load_spec

    specs = {n: load_spec(ROOT / "configs" / "campaigns" / f"{n}.toml")
             for n in ("gain-region", "latency", "wind")}
    sizes = {n: math.prod(len(ax.values) for ax in s.axes) for n, s in specs.items()}
    assert sizes == {"gain-region": 280, "latency": 90, "wind": 60}
    pts = expand(specs["latency"])  # every run valid; the latency is the true and the configured one
    assert {(p.cfg.sim.camera.latency_s, p.cfg.video.latency_s) for p in pts} == {
        (v, v) for v in (0.0, 0.05, 0.1, 0.15, 0.2, 0.25)}


def _report(exit_reason="completed", collided=False, settle=5.0, err=0.02, failsafes=()):
    return {"exit_reason": exit_reason, "collided": collided, "settle_time_s": settle,
            "d_final_rel_error": err, "min_clearance_m": 0.5, "failsafes": list(failsafes)}


def test_outcomes_from_report_figures():
    pts = expand(parse_spec({"scenario": "flat"}))
    row = lambda rep, error="": make_row(pts[0], "c", rep, wall_s=1.0, error=error)  # noqa: E731
    assert row(_report())["outcome"] == "completed"
    assert row(_report(settle=None))["outcome"] == "oscillating"
    assert row(_report(exit_reason="collision", collided=True))["outcome"] == "collision"
    fs = {"kind": "low_clearance", "action": "climb", "reason": "d", "t_s": 1.0}
    assert row(_report(failsafes=[fs]))["outcome"] == "failsafe"
    assert row(_report(failsafes=[fs | {"action": "alarm"}]))["outcome"] == "completed"
    assert row(None, "RunTimeout: timed out")["outcome"] == "error"
    assert classify({"exit_reason": "not_ready"}) == "failsafe"
    # tipping over on a steep ramp while landing after a settled follow is not the loop's collision
    hit = {"collision": {"t_s": 33.5, "reason": "rotor arm hit the terrain"},
           "transitions": [{"t_s": 6.8, "to": "FOLLOWING"}, {"t_s": 31.9, "to": "LANDING"}]}
    landed = row(_report(exit_reason="collision", collided=True) | hit)
    assert landed["collision_phase"] == "landing" and landed["outcome"] == "completed"
    hit["collision"]["t_s"] = 20.0
    assert row(_report(exit_reason="collision", collided=True) | hit)["outcome"] == "collision"


def test_the_map_and_the_disagreements_from_a_stored_result(tmp_path, capsys):
    """Four stored runs, one of each kind of (dis)agreement with region (23)."""
    raw = {"scenario": "paper-experiment", "set": ["control.allow_outside_region=true"],
           "axis": [{"key": "control.kd", "per": "control.kp", "values": [0.003, 0.5]},
                    {"key": "sim.terrain.segments[1].slope_pct", "values": [0.0, 57.7]}]}
    store = ResultStore(tmp_path / "c")
    # theory: (0.003, 0 %) stable, (0.003, 30°) unstable (below λ tan α), (0.5, *) stable
    figures = {(0.003, 0.0): _report(), (0.003, 57.7): _report(),  # the 2nd: disagrees
               (0.5, 0.0): _report(), (0.5, 57.7): _report(exit_reason="collision", collided=True)}
    for p in expand(parse_spec(raw)):
        key = (p.params["control.kd/control.kp"], p.params["sim.terrain.segments[1].slope_pct"])
        store.write(make_row(p, "stored", figures[key], wall_s=10.0))
    assert store.consolidate() is not None
    table = pq.read_table(tmp_path / "c" / "results.parquet")
    assert table.num_rows == 4 and read_results(tmp_path / "c").num_rows == 4
    rows = table.to_pylist()
    bad = disagreements(rows)
    assert sorted((d["kd_over_kp"], round(d["slope_deg"]), d["outcome"]) for d in bad) == [
        (0.003, 30, "completed"), (0.5, 30, "collision")]
    assert all(math.isclose(r["kd_over_kp"], r["kd"] / r["kp"]) for r in rows)
    png = tmp_path / "map.png"
    assert main(["campaign-plot", str(tmp_path / "c"), "--out", str(png)]) == 0
    out = capsys.readouterr().out
    assert "2 agree, 2 disagree" in out
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
    assert main(["campaign-plot", str(tmp_path / "c"), "--x", "nope"]) == 2
