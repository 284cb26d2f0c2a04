"""Closed-loop flights on the built-in simulator (lockstep, seeded), asserting outcomes (issue 6 §8).

Each flight goes through the whole stack: the world and its ArduPilot-like emulator, MAVLink encoded
and decoded over an in-memory byte pipe, the video through the in-process source, the flow front-end,
the latency-aware estimator, the supervisor and the law (11).
"""

from __future__ import annotations

import numpy as np
import pytest

from groundstation.cli.session import close_run, fly_sim
from groundstation.config import load_scenario
from groundstation.core.safety import FailsafeKind
from groundstation.flight.fsm import FlightState
from groundstation.flight.types import ExitReason

pytestmark = pytest.mark.slow


# The plan's latency excitation before engage (issue 13 §6, on by default) adds ~3.5 s to every
# flight; it flies in the paper-experiment flight below (and tests/flight/test_latency_excitation.py),
# the others test something else and leave it out.
NO_EXCITE = "flight.excite_before_engage=false"


def _fly(name, overrides=(), log_dir=None, on_tick=None, duration_s=None, excite=False):
    cfg = load_scenario(name, ([] if excite else [NO_EXCITE]) + list(overrides))
    rep, run, sim = fly_sim(cfg, lockstep=True, log_dir=log_dir, on_tick=on_tick, duration_s=duration_s)
    return cfg, rep, run, sim


@pytest.fixture(scope="module")
def paper_experiment(tmp_path_factory):
    log = tmp_path_factory.mktemp("pe") / "log"
    cfg, rep, run, sim = _fly("paper-experiment", log_dir=log, excite=True)
    close_run(run, sim)
    return cfg, rep, log


def test_paper_experiment_converges_to_A_d_star(paper_experiment):
    """R̂t = I3 over the 14° ramp with gains inside (28): d → A d* (eq. 21) within 10 %."""
    cfg, rep, _ = paper_experiment
    assert rep["exit_reason"] == ExitReason.COMPLETED.value, rep
    assert rep["collided"] is False
    assert rep["window_tilt_deg"] == pytest.approx(14.04, abs=0.1)
    # the expected equilibrium is A d*, not d*: eq. (21) with the exact lambda
    assert rep["d_star_m"] == pytest.approx(0.7897, abs=2e-3)
    assert abs(rep["d_final_rel_error"]) <= 0.10, rep
    assert rep["failsafes"] == []
    assert rep["kp"] == cfg.control.kp and rep["video_latency_s"] > 0 and rep["imu_rate_hz"] == 15.0


def test_hover_throttle_is_learned_in_flight(paper_experiment):
    _, rep, _ = paper_experiment
    # the emulated vehicle's MOT_THST_HOVER (0.39) is 8 % off its true hover throttle (0.36)
    assert abs(rep["hover_throttle_final"] - rep["hover_throttle_true"]) < 0.01


def test_replay_reproduces_the_recorded_run_exactly(paper_experiment):
    from groundstation.logs.replay import replay

    _, rep, log = paper_experiment
    # the plan's latency excitation (issue 13 §6) flew too: its commands and flags replay as well
    assert rep["video_latency"]["excitation_runs"][0]["ended"] == "confident", rep["video_latency"]
    res = replay(log)
    assert res.commands > 500 and res.estimates > 500 and res.frames > 1000
    assert res.command_max_abs_diff == 0.0 and res.estimate_max_abs_diff == 0.0
    # that a changed gain shows in the replayed commands: tests/logs/test_replay_fixtures.py


def test_flight_log_is_complete_and_readable(paper_experiment, tmp_path):
    from pymavlink import mavutil

    from groundstation.logs.plots import write_plots
    from groundstation.logs.recorder import read_frames, read_signals

    _, rep, log = paper_experiment
    m = mavutil.mavlink_connection(str(log / "flight.tlog"))
    types: dict[str, int] = {}
    while (msg := m.recv_match()) is not None:
        types[msg.get_type()] = types.get(msg.get_type(), 0) + 1
    assert types.get("SET_ATTITUDE_TARGET", 0) > 500  # ours, outgoing
    assert types.get("ATTITUDE", 0) > 500 and types.get("HEARTBEAT", 0) > 50  # theirs, incoming
    frames = read_frames(log)
    assert len(frames) == rep["frames_processed"]
    records = read_signals(log)
    kinds = {r["type"] for r in records}
    assert {"sample", "tick", "flow", "estimate", "command", "transition", "truth", "health"} <= kinds
    # each usable flow keeps up to 32 of its inlier tracks (the MCAP export draws them), in the image
    cfg = paper_experiment[0]
    tracks = [r["tracks_px"] for r in records if r["type"] == "flow" and r["ok"]]
    assert tracks and all(0 < len(t) <= 32 for t in tracks)
    uv = np.array([row for t in tracks for row in t])
    assert uv.min() >= 0 and uv[:, 0::2].max() < cfg.camera.width_px
    assert uv[:, 1::2].max() < cfg.camera.height_px
    figs = write_plots(log, tmp_path / "figs")
    assert all(p.stat().st_size > 10000 for p in figs)


def test_video_cut_triggers_the_failsafe_and_the_vehicle_lands():
    # the scenario's cut at 30 s moved to 14 s (following from about 5 s): the same cut, sooner
    cfg, rep, run, sim = _fly("video-dropout", ["sim.camera.dropouts=[{t_s=14.0, duration_s=2.0}]",
                                                "flight.follow_time_s=20", "sim.duration_s=40"])
    close_run(run, sim)
    assert rep["collided"] is False
    fs = rep["failsafes"]
    assert fs and fs[0]["kind"] in (FailsafeKind.VIDEO_STALE.value, FailsafeKind.FLOW_QUALITY.value)
    cut = next(c for c in cfg.sim.camera.dropouts)
    # the first frame missing is the one captured at the cut; it would have arrived latency later
    t_first_missing = cut.t_s + cfg.sim.camera.latency_s
    t_fs = fs[0]["t_s"] + run.app.t_start_s - _t0(run)  # report times are relative to the start
    assert 0.0 < t_fs - t_first_missing <= cfg.failsafe.video_stale_s + 0.1
    states = [t["to"] for t in rep["transitions"]]
    assert "FOLLOWING" in states and states.index("FOLLOWING") < states.index("HOLD")
    assert "HOLD" in states and "LANDING" in states and states[-1] == "DISARMED"
    assert rep["exit_reason"] == ExitReason.FAILSAFE.value


def _t0(run) -> float:
    return run.app.clock.now() - run.sim.world.t_s


def test_pilot_mode_switch_stops_commanding_within_one_telemetry_period():
    t_switch = 15.0  # world time, mid-follow (following from ~5 s)
    ev = f'[{{t_s = {t_switch}, kind = "mode", value = "ALT_HOLD"}}]'
    cfg, rep, run, sim = _fly("flat", [f"sim.pilot_events={ev}", "flight.follow_time_s=30"], duration_s=22.0)
    try:
        sup = run.app.supervisor
        fs = [f for f in sup.failsafes if f.kind is FailsafeKind.PILOT_OVERRIDE]
        assert fs, rep["failsafes"]
        # the switch came while following
        assert any(tr.new is FlightState.FOLLOWING and tr.t_s < fs[0].t_s for tr in run.app.fsm.transitions)
        detected = fs[0].t_s - _t0(run)
        # the vehicle reports the mode in its next heartbeat (1 Hz): detected within one period
        assert t_switch <= detected <= t_switch + 1.0 + 0.1
        assert run.app.fsm.state in (FlightState.ABORTED, FlightState.DISARMED)
        # no attitude target after the detection
        assert sim.emulator is not None
        last_target = getattr(sim.emulator, "last_target_t_s", None)
        if last_target is not None:
            assert last_target <= detected + 0.05
        assert rep["exit_reason"] == ExitReason.PILOT_OVERRIDE.value
        assert rep["collided"] is False
    finally:
        close_run(run, sim)


def test_link_loss_is_a_failsafe():
    from groundstation.cli.session import start_sim_flight

    t_cut = 14.0  # world time, mid-follow (following from ~5 s)
    cfg = load_scenario("flat", ["flight.follow_time_s=20", NO_EXCITE])
    run, sim = start_sim_flight(cfg, lockstep=True)

    def cut(app):
        if sim.world.t_s >= t_cut and sim.runner.emulator is not None:
            sim.runner.emulator = None  # the autopilot goes silent

    run.on_tick = cut
    try:
        run.run_lockstep(26.0)
        fs = [f for f in run.app.supervisor.failsafes if f.kind is FailsafeKind.LINK_LOST]
        assert fs, run.app.supervisor.failsafes
        assert any(tr.new is FlightState.FOLLOWING and tr.t_s < fs[0].t_s for tr in run.app.fsm.transitions)
        assert fs[0].t_s - _t0(run) - t_cut <= cfg.failsafe.link_lost_s + 0.2
        assert run.app.fsm.state is FlightState.ABORTED
    finally:
        close_run(run, sim)


def test_gains_outside_region_are_refused_and_nothing_engages():
    # the plan waits for the engage readiness (flight.ready_wait_s), then lands with the reason
    cfg, rep, run, sim = _fly("flat", ["control.kd=0.001", "control.kp=2.8", "flight.ready_wait_s=2"],
                              duration_s=40.0)
    close_run(run, sim)
    assert rep["following_s"] == 0.0
    assert rep["exit_reason"] == ExitReason.NOT_READY.value, rep["plan_detail"]
    assert "engage refused: gains: " in rep["plan_detail"] and "(23)" in rep["plan_detail"]
    assert rep["collided"] is False


def test_same_seed_same_flight():
    a = _fly("flat", ["flight.follow_time_s=4"], duration_s=14.0)
    close_run(a[2], a[3])
    b = _fly("flat", ["flight.follow_time_s=4"], duration_s=14.0)
    close_run(b[2], b[3])
    ta = np.array([(p.t_s, p.clearance_m) for p in a[3].truth_points()])
    tb = np.array([(p.t_s, p.clearance_m) for p in b[3].truth_points()])
    assert ta.shape == tb.shape and np.array_equal(ta, tb)
    assert a[1]["following_s"] > 0.0  # the follow is part of what is compared


@pytest.mark.parametrize("kind", ["freeze", "black"])  # "stuck": tests/vision/test_frontend.py
def test_camera_fault_is_no_flow_and_a_failsafe_never_a_false_clearance(kind):
    """Frames keep coming, but they stop showing the motion: the front-end calls them frozen, no
    flow reaches the estimator (d̂ does not climb, as it did when they were measured as w = 0), and
    the video failsafe fires within its threshold of the first bad frame's arrival."""
    t_fault = 14.0  # following from about 8 s
    overrides = ["sim.camera.dropouts=[]", "flight.follow_time_s=20", "sim.duration_s=40",
                 f'sim.camera.faults=[{{kind="{kind}", t_s={t_fault}, duration_s=2.0}}]']
    d_during: list[tuple[float, float]] = []

    def watch(app):
        est = app.current.estimate
        if est is not None and est.valid:
            d_during.append((app.clock.now(), est.d_m))

    cfg, rep, run, sim = _fly("video-dropout", overrides, on_tick=watch)
    close_run(run, sim)
    assert rep["collided"] is False
    fe = run.app.pipeline.vision.frontend
    st = fe.stats.by_status if fe is not None else {}
    # frozen (the same view) or nothing to track (a covered lens): either way no flow
    assert st.get("frozen", 0) + st.get("no_texture", 0) >= 25, st
    fs = rep["failsafes"]
    assert fs and fs[0]["kind"] in (FailsafeKind.VIDEO_STALE.value, FailsafeKind.FLOW_QUALITY.value)
    t_first_bad = t_fault + cfg.sim.camera.latency_s
    t_fs = fs[0]["t_s"] + run.app.t_start_s - _t0(run)
    assert 0.0 < t_fs - t_first_bad <= cfg.failsafe.video_stale_s + 0.1
    t0 = _t0(run)
    d_fault = [d for t, d in d_during if t_fault <= t - t0 < t_fault + 2.0]
    assert d_fault and max(d_fault) < 1.5, d_fault[-5:]
    states = [t["to"] for t in rep["transitions"]]
    assert "HOLD" in states and states[-1] == "DISARMED"
