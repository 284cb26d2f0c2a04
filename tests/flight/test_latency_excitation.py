"""The latency excitation before engage (issue 13 §6): the oscillation, its run in the supervisor,
the one tilt limit, and in closed loop on the built-in simulator (lockstep): a camera whose true
latency is 150 ms, 80 ms configured, is measured before engaging, and is not without it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from groundstation.cli.session import close_run, fly_sim
from groundstation.config import ConfigError, load_config, load_scenario
from groundstation.core.excitation import ExcitationAxis, ExcitationParams, angle_rad, end_time_s
from groundstation.core.frames import quat_to_rot, tilt_of
from groundstation.flight.command import Commander, CommandInputs
from groundstation.flight.excitation import Excitation
from groundstation.flight.fsm import FlightState
from groundstation.flight.records import Setpoints
from groundstation.flight.requests import Request, RequestKind
from groundstation.flight.types import CommandMode
from tests.flight.test_supervisor import fly_to_following, obs, rig  # noqa: F401  (fixture)

TRUE_LATENCY_S = 0.15
CONFIGURED_S = 0.08
P = ExcitationParams(ExcitationAxis.ROLL, math.radians(4.0), 1.0, 10.0)


# --- the oscillation (pure) ------------------------------------------------------------------


def test_angle_starts_without_a_step_and_reaches_the_amplitude():
    assert angle_rad(P, 0.0) == 0.0 and angle_rad(P, -1.0) == 0.0
    assert abs(angle_rad(P, 0.01)) < 1e-4  # faded in: no step at the start
    assert angle_rad(P, 1.25) == pytest.approx(P.amplitude_rad, rel=1e-9)  # after the fade
    assert angle_rad(P, 10.5) == 0.0
    t = np.arange(1.0, 10.0, 1e-3)
    rate = np.gradient([angle_rad(P, x) for x in t], t)
    assert np.sqrt(np.mean(rate**2)) == pytest.approx(P.rate_rms_rad_s, rel=1e-3)


def test_an_early_end_waits_for_the_next_zero_of_the_sine():
    for t_rel in (0.0, 0.1, 2.26, 3.5, 9.9):
        end = end_time_s(P, t_rel)
        assert t_rel <= end <= t_rel + 0.5 + 1e-12
        assert abs(angle_rad(P, end)) < 1e-9
    assert end_time_s(P, 30.0) == P.last_s == 10.0
    odd = ExcitationParams(ExcitationAxis.YAW, 0.05, 0.7, 3.0)  # 3 s is not a whole half period
    assert odd.last_s == pytest.approx(4 * 0.5 / 0.7) and abs(angle_rad(odd, odd.last_s)) < 1e-9


def test_params_refuse_nonsense():
    with pytest.raises(ValueError, match="frequency_hz"):
        ExcitationParams(ExcitationAxis.ROLL, 0.05, 0.0, 5.0)


def test_configuration_keys_have_ranges():
    cfg = load_config()
    assert cfg.flight.excite_before_engage is True  # on by default in a plan
    assert cfg.flight.excitation().axis is ExcitationAxis.ROLL
    for bad in ("flight.excite_amplitude_deg=20", "flight.excite_frequency_hz=0",
                "flight.excite_duration_s=0.5", 'flight.excite_axis="pitch"'):
        with pytest.raises(ConfigError, match=bad.split("=")[0].split(".")[1]):
            load_config(None, [bad])


# --- the run -----------------------------------------------------------------------------------


def test_run_ends_at_a_zero_once_measured_during_it_and_when_hover_is_left():
    ex = Excitation(P)
    ex.start(10.0)
    assert ex.update(10.5, measured_at_s=9.0, hovering=True)  # measured before it began: goes on
    assert ex.update(12.2, measured_at_s=12.2, hovering=True)  # measured: ends at the next zero
    assert ex.update(12.45, measured_at_s=12.2, hovering=True)
    assert not ex.update(12.51, measured_at_s=12.2, hovering=True)
    assert ex.runs[-1].ended == "confident" and ex.runs[-1].t_end_s == pytest.approx(12.5)
    assert ex.angle_rad(12.6) == 0.0
    ex.start(20.0)
    assert not ex.update(20.3, None, hovering=False, state="HOLD")
    assert ex.runs[-1].ended == "left HOVER (HOLD)" and not ex.active


def test_supervisor_runs_it_in_hover_only(rig):  # noqa: F811
    cfg, fsm, veh, sup = rig
    t = fly_to_following(cfg, fsm, veh, sup)  # in FOLLOWING: refused
    res = sup.request(Request(RequestKind.EXCITE, source="web"), obs(veh, t, height_m=1.0))
    assert not res.accepted and "HOVER" in res.reason
    assert sup.request(Request(RequestKind.DISENGAGE), obs(veh, t, height_m=1.0)).accepted
    assert fsm.state is FlightState.HOVER
    res = sup.request(Request(RequestKind.EXCITE, source="web"), obs(veh, t, height_m=1.0))
    assert res.accepted, res.reason
    veh.settle(t)
    assert sup.step(obs(veh, t + 0.1, height_m=1.0)) is CommandMode.EXCITE
    # a confident estimate during the run ends it at the next zero of its sine
    later = obs(veh, t + 3.2, height_m=1.0, latency_measured_at_s=t + 3.2)
    assert sup.step(later) is CommandMode.EXCITE
    assert sup.step(obs(veh, t + 3.45, height_m=1.0, latency_measured_at_s=t + 3.2)) is CommandMode.EXCITE
    assert sup.step(obs(veh, t + 3.55, height_m=1.0, latency_measured_at_s=t + 3.2)) is CommandMode.HOLD_LEVEL
    assert sup.excitation.runs[-1].ended == "confident"


def test_roll_goes_through_the_one_tilt_limit():
    cfg = load_config(None, ["control.tilt_max_deg=2", "flight.excite_amplitude_deg=6"])
    com = Commander(cfg)
    com.yaw_hold_rad = 0.3
    sp = Setpoints(cfg.control.kp, cfg.control.kd, cfg.control.omega_star, cfg.control.v_star_mps)
    com.enter(CommandMode.EXCITE)
    cmd = com.command(CommandInputs(0.0, CommandMode.EXCITE, None, np.zeros(3), sp,
                                    excitation_rad=math.radians(6.0)))
    assert cmd is not None and cmd.saturated == ("tilt",)
    assert math.degrees(tilt_of(quat_to_rot(cmd.q_ned_frd))) == pytest.approx(2.0, abs=1e-6)
    small = com.command(CommandInputs(0.0, CommandMode.EXCITE, None, np.zeros(3), sp,
                                      excitation_rad=math.radians(1.5)))
    assert small is not None and small.saturated == ()
    R = quat_to_rot(small.q_ned_frd)
    roll = math.atan2(R[2, 1], R[2, 2])  # ZYX roll of the commanded attitude
    assert roll == pytest.approx(math.radians(1.5), abs=1e-9)


# --- closed loop, lockstep ---------------------------------------------------------------------


def _fly_to_engage(extra: list[str], duration_s: float = 12.5):
    """flat: true latency 150 ms, 80 ms configured; the flight stops soon after engaging."""
    cfg = load_scenario("flat", [f"sim.camera.latency_s={TRUE_LATENCY_S}",
                                 f"video.latency_s={CONFIGURED_S}", *extra])
    seen: dict = {"excite_tilt_deg": []}

    def on_tick(app):
        snap = app.snapshot()
        if snap is None:
            return
        if snap.command_mode is CommandMode.EXCITE and snap.tilt_deg is not None:
            seen["excite_tilt_deg"].append(snap.tilt_deg)
        if snap.state is FlightState.HOVER and snap.command_mode is CommandMode.NONE:
            seen.setdefault("hover", snap)  # after a GUIDED take-off the vehicle holds itself
        if snap.state is FlightState.FOLLOWING and "engage" not in seen:
            seen["engage"] = snap
            seen["preflight"] = {c.name: c for c in app.preflight.checks}["video latency"]

    rep, run, sim = fly_sim(cfg, lockstep=True, on_tick=on_tick, duration_s=duration_s)
    close_run(run, sim)
    return cfg, rep, seen


@pytest.mark.slow
def test_excitation_measures_the_latency_before_engage():
    cfg, rep, seen = _fly_to_engage([])
    lat = rep["video_latency"]
    eng = lat["at_engage"]
    assert eng is not None, rep["transitions"]
    assert eng["status"] == "measured", eng
    assert abs(eng["latency_s"] - TRUE_LATENCY_S) <= 0.010, eng
    assert lat["excitation_runs"][0]["ended"] == "confident", lat
    assert rep["failsafes"] == []
    # the dashboard's fields and the pre-flight report say so too
    snap = seen["engage"]
    assert snap.video_latency_measured and snap.video_latency_status.startswith("measured")
    assert abs(snap.video_latency_s - TRUE_LATENCY_S) <= 0.010
    assert seen["preflight"].ok is True and seen["preflight"].detail.startswith("measured")
    # the roll stayed a few degrees (amplitude plus the hold's own small tilt)
    assert seen["excite_tilt_deg"] and max(seen["excite_tilt_deg"]) <= cfg.flight.excite_amplitude_deg + 1.0
    # that a flight with the excitation replays exactly: test_closed_loop.py (paper-experiment)


@pytest.mark.slow
def test_without_the_excitation_the_latency_stays_configured_only():
    cfg, rep, seen = _fly_to_engage(["flight.excite_before_engage=false"], duration_s=9.0)
    eng = rep["video_latency"]["at_engage"]
    assert eng is not None, rep["transitions"]
    assert eng["status"] == "configured only" and eng["latency_s"] == CONFIGURED_S, eng
    assert rep["video_latency"]["excitation_runs"] == []
    # why: the smooth hover rotates less than the estimator's floor
    assert eng["excitation_rad_s"] is not None
    assert eng["excitation_rad_s"] < cfg.video.latency_min_excitation_rad_s
    snap = seen["engage"]
    assert not snap.video_latency_measured and snap.video_latency_status.startswith("configured only")
    # the command in force (the dashboard's glance shows it): from engage on, none in the hover
    assert snap.thrust_n is not None and snap.thrust_n > 0.0 and snap.tilt_deg is not None
    assert seen["hover"].thrust_n is None and seen["hover"].tilt_deg is None
    assert seen["preflight"].ok is None and "configured only" in seen["preflight"].detail
