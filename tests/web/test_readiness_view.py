"""The dashboard's state-to-view functions without a browser (issue 14 §1, §2): the Take off and
Engage buttons disabled with the readiness reason until it passes, the live readiness list, and
an estimate that is not valid shown as "—" and plotted as NaN, never as a number; the command
only while one is streamed."""

from __future__ import annotations

import math
import re

import numpy as np

from groundstation.config import load_config
from groundstation.core.types import FlightMode, VehicleStatus
from groundstation.flight.fsm import FlightState
from groundstation.flight.preflight import PreflightReport
from groundstation.flight.readiness import estimate_validity
from groundstation.flight.records import Setpoints
from groundstation.flight.snapshot import AppSnapshot, EstimateView
from groundstation.flight.types import CommandMode, Observations
from groundstation.ports import LinkHealth, VideoHealth
from web import panels
from web.glance import LinkQuality, glance_html
from web.plots import D_STAR, THRUST, TILT, WX, WZ, D, History, plot_columns
from web.readiness import ENGAGE_HINT, TAKEOFF_HINT, controls_view, readiness_html

CFG = load_config()
SP = Setpoints(CFG.control.kp, CFG.control.kd, CFG.control.omega_star, CFG.control.v_star_mps)


def observe(t: float = 50.0, **kw) -> Observations:
    base = dict(
        t_s=t, status=VehicleStatus(t, FlightMode.GUIDED, True, 0, 3), heartbeat_age_s=0.3,
        message_age_s=0.02, telemetry_age_s=0.05, frame_age_s=0.04, valid_flow_age_s=0.04, height_m=1.0,
        clearance_m=1.02, lyapunov=0.01, preflight_ok=True, flow_valid_for_s=5.0, estimate_valid=True)
    base.update(kw)
    return Observations(**base)


def snapshot(state: FlightState, obs: Observations, *, d_m: float = 1.02, sp: Setpoints = SP,
             thrust_n: float | None = None, tilt_deg: float | None = None) -> AppSnapshot:
    """A snapshot as build_snapshot makes it (its readiness is computed from ``obs`` and ``CFG``)."""
    valid, why = estimate_validity(state, obs, CFG)
    est = EstimateView(
        d_m=d_m, d_dot_mps=0.01, w_x=0.29, w_z=0.002, slope_deg=0.5, slope_sigma_deg=1.0,
        normal_ned=np.array([0.0, 0.0, 1.0]), lyapunov=obs.lyapunov,
        clearance_margin_m=d_m - CFG.failsafe.d_min_m, valid=valid, invalid_reason="" if valid else why)
    armed = obs.status is not None and obs.status.armed
    return AppSnapshot(
        t_s=obs.t_s, state=state, state_reason="", command_mode=CommandMode.NONE,
        vehicle_mode=FlightMode.GUIDED, armed=armed,
        link=LinkHealth(obs.t_s, True, obs.heartbeat_age_s),
        video=VideoHealth(obs.t_s, 25.0, 100, 0, 0, 0, obs.frame_age_s, True), video_latency_s=0.08,
        video_latency_confidence=None, estimate=est, command=None, thrust_n=thrust_n, tilt_deg=tilt_deg,
        failsafes=(), prearm_reasons=(), statustexts=(), preflight=PreflightReport(),
        kp=sp.kp, kd=sp.kd, omega_star=sp.omega_star, v_star_mps=sp.v_star_mps, d_star_m=sp.d_star_m,
        region_lower=0.0, region_upper=1.0, region_ok=True, hover_throttle=0.39, attitude_q=None,
        position_ned=None, velocity_ned=None, battery=None, frame=None, flow_uv0=None, flow_uv1=None,
        flow_inliers=None, frames_processed=100, truth=None, terrain=(), observations=obs,
        cfg=CFG)


def test_no_snapshot_yet_both_disabled():
    v = controls_view(None)
    assert v.takeoff.disabled and v.engage.disabled and "no data" in v.engage.hint
    assert "no data" in readiness_html(None)


def test_on_the_ground_engage_disabled_with_the_reason_takeoff_follows_arming():
    ready = snapshot(FlightState.READY, observe(status=VehicleStatus(50.0, FlightMode.GUIDED, False, 0, 3)))
    v = controls_view(ready)
    assert v.engage.disabled and v.engage.hint.startswith("engage not ready: state: READY (take off first)")
    assert v.takeoff.disabled and "take-off not ready: state: READY (arm first)" in v.takeoff.hint
    assert "armed: the vehicle does not report armed" in v.takeoff.hint
    armed = snapshot(FlightState.ARMED, observe(height_m=0.0))
    v = controls_view(armed)
    assert not v.takeoff.disabled and v.takeoff.hint == TAKEOFF_HINT
    assert v.engage.disabled
    html = readiness_html(armed)
    assert "take off: ready" in html and "engage: not ready" in html
    assert html.index("take off") < html.index("engage")  # the next step first, in full


def test_hovering_engage_waits_for_one_second_of_flow():
    early = snapshot(FlightState.HOVER, observe(flow_valid_for_s=0.33))
    v = controls_view(early)
    assert v.engage.disabled
    assert v.engage.hint == "engage not ready: flow: usable for 0.33 s of the 1 s needed"
    html = readiness_html(early)
    assert "engage: not ready" in html and "usable for 0.33 s of the 1 s needed" in html
    assert html.index("engage") < html.index("take off")  # airborne: engage's list first
    assert html.count("✗") == 1 and html.count("✓") == 7  # the 8 engage checks, one failing
    later = snapshot(FlightState.HOVER, observe(flow_valid_for_s=1.2))
    v = controls_view(later)
    assert not v.engage.disabled and v.engage.hint == ENGAGE_HINT
    assert "engage: ready" in readiness_html(later)


def test_several_reasons_are_all_named_and_the_override_passes_only_the_region():
    outside = Setpoints(2.8, 0.001, SP.omega_star, SP.v_star_mps)
    s = snapshot(FlightState.HOVER, observe(clearance_m=0.2, telemetry_age_s=0.9), d_m=0.2, sp=outside)
    hint = controls_view(s).engage.hint
    for words in ("gains: ", "(23)", "clearance: 0.20 m, not above d_min 0.3 m",
                  "telemetry: attitude 0.90 s"):
        assert words in hint, hint
    over = controls_view(s, override=True).engage
    assert over.disabled and "gains" not in over.hint and "clearance" in over.hint
    only_region = snapshot(FlightState.HOVER, observe(), sp=outside)
    assert controls_view(only_region).engage.disabled
    assert not controls_view(only_region, override=True).engage.disabled


NUMBER = re.compile(r"[-+]?\d+\.\d+")


def _row(html: str, key: str) -> str:
    i = html.index(key)
    return html[i:html.index("</tr>", i)]


def test_invalid_estimate_is_a_dash_never_a_number():
    # after landing: disarmed, the estimator still says valid with d = 143 m
    landed = snapshot(FlightState.READY, observe(status=VehicleStatus(50.0, FlightMode.LAND, False, 0, 3)),
                      d_m=143.0)
    est = panels.estimator_html(landed)
    assert "143" not in est and "not valid" in est and "on the ground" in est
    for key in ("d (d*)", "ḋ", "w_z", "Lyapunov", "clearance margin"):
        assert panels.ABSENT in _row(est, key), key
    assert NUMBER.findall(_row(est, "clearance margin")) == []
    assert panels.GREEN not in _row(est, "clearance margin")  # no green margin for an invalid d
    assert "(1.00 m)" in _row(est, "d (d*)")  # the set-point d* is still shown
    g = glance_html(landed, LinkQuality().update(landed.link))
    assert "143" not in g and re.search(f"data-testid='glance-d'[^>]*>{panels.ABSENT}<", g)
    # in flight without usable flow
    noflow = snapshot(FlightState.HOVER, observe(valid_flow_age_s=2.0, flow_valid_for_s=0.0))
    assert "no usable flow for 2.00 s" in panels.estimator_html(noflow)
    assert re.search(f"data-testid='glance-d'[^>]*>{panels.ABSENT}<",
                     glance_html(noflow, LinkQuality().update(noflow.link)))


def test_valid_estimate_is_shown():
    s = snapshot(FlightState.FOLLOWING, observe(), thrust_n=4.9, tilt_deg=3.2)
    est = panels.estimator_html(s)
    assert "1.02 m" in _row(est, "d (d*)") and "+0.72 m" in _row(est, "clearance margin")
    assert "4.90 N" in _row(est, "thrust / tilt") and "3.2 °" in _row(est, "thrust / tilt")
    assert re.search("data-testid='glance-d'[^>]*>1.02 m<", glance_html(s, LinkQuality().update(s.link)))


def test_no_command_streamed_no_thrust_shown():
    s = snapshot(FlightState.READY, observe(status=VehicleStatus(50.0, FlightMode.LAND, False, 0, 3)))
    row = _row(panels.estimator_html(s), "thrust / tilt")
    assert NUMBER.findall(row) == [] and row.count(panels.ABSENT) == 2


def test_plots_get_nan_for_invalid_estimates_and_absent_commands():
    h = History(16)
    ok = snapshot(FlightState.FOLLOWING, observe(t=1.0), thrust_n=4.9, tilt_deg=3.0)
    down = VehicleStatus(2.0, FlightMode.LAND, False, 0, 3)
    landed = snapshot(FlightState.READY, observe(t=2.0, status=down), d_m=160.0)
    again = snapshot(FlightState.FOLLOWING, observe(t=3.0), d_m=1.1, thrust_n=5.0, tilt_deg=2.0)
    for s in (ok, landed, again):
        assert h.add(s)
    rows = h.window(1e9)
    assert rows[0, D] == 1.02 and rows[2, D] == 1.1 and rows[0, THRUST] == 4.9
    assert all(math.isnan(rows[1, c]) for c in (D, WX, WZ, THRUST, TILT))  # a gap, not 160 m
    assert rows[1, D_STAR] == SP.d_star_m  # the set-point stays drawn
    assert not np.any(rows[:, D] > 100.0)


def test_a_series_without_any_valid_value_does_not_blank_the_set_point():
    """uplot's auto-range is NaN when one series is all NaN (the whole plot goes blank): such a
    series gets one sample on top of another's, the rest stays NaN."""
    rows = np.full((5, 9), np.nan)
    rows[:, D_STAR] = 1.0
    d, d_star = plot_columns(rows, [D, D_STAR])
    assert np.isfinite(d).sum() == 1 and d[0] == d_star[0] == 1.0  # coincides with d*
    assert np.all(d_star == 1.0)
    rows[3, D] = 0.9  # one valid d: sent as it is
    d, _ = plot_columns(rows, [D, D_STAR])
    assert np.isfinite(d).sum() == 1 and d[3] == 0.9
    alone = plot_columns(rows, [THRUST])[0]  # nothing to copy: absent, all NaN
    assert np.all(np.isnan(alone))


def test_the_y_range_is_set_from_the_valid_values_and_changes_only_in_steps():
    """uplot's own auto-range blanks a plot whose first sample in view is NaN (seen in chromium):
    the range is computed here from the finite values, rounded outward."""
    from web.plots import y_range

    d = np.array([np.nan, np.nan, 0.93, 1.02, 1.07])
    lo, hi = y_range([d, np.full(5, 1.0)])
    assert lo < 0.93 and hi > 1.07 and hi - lo < 0.5
    assert y_range([d + 0.01, np.full(5, 1.0)]) == (lo, hi)  # a small move: the same range
    assert y_range([np.full(3, np.nan)]) is None  # nothing valid: the last range stays
    c_lo, c_hi = y_range([np.full(4, 0.3)])  # a constant: padded around it
    assert c_lo < 0.3 < c_hi
    assert y_range([np.array([np.inf, 2.0])]) == y_range([np.array([2.0])])
