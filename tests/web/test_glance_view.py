"""The dashboard's new views without a browser (issue 14 §3, §4): the at-a-glance block (height,
clearance, ground speed against v*, attitude, link quality; "—" when not valid), the recent packet
loss, the controls' disabled flags and reasons per access and state, the message log (severities,
times relative to arming, failsafes returned once for the toasts)."""

from __future__ import annotations

import dataclasses
import re

import numpy as np

from groundstation.core.safety import FailsafeKind
from groundstation.core.types import FlightMode, StatusText, VehicleStatus
from groundstation.flight.fsm import FlightState, Transition
from groundstation.flight.types import CommandMode, FailsafeEvent
from groundstation.ports import LinkHealth
from tests.web.test_readiness_view import observe, snapshot
from web import panels
from web.buttons import WATCH_HINT, Access, buttons_view
from web.glance import LinkQuality, attitude_svg, command_text, glance_html, roll_pitch_deg
from web.messages import MessageLog
from web.plots import SPEED, V_STAR, History

ABSENT = panels.ABSENT


def _value(html: str, test_id: str) -> str:
    m = re.search(f"data-testid='{test_id}'[^>]*>([^<]*)<", html)
    assert m, (test_id, html)
    return m.group(1)


def _flying(**kw):
    s = snapshot(FlightState.FOLLOWING, observe(height_m=1.23, telemetry_age_s=0.05))
    link = LinkHealth(s.t_s, True, 0.3, rates_hz={"ATTITUDE": 15.0, "LOCAL_POSITION_NED": 4.0},
                      requested_hz={"ATTITUDE": 15.0, "LOCAL_POSITION_NED": 10.0}, rtt_s=0.004,
                      packets_seen=990, packets_lost=10)
    base = dict(velocity_ned=np.array([0.3, 0.4, 0.0]), link=link, armed_at_s=s.t_s - 12.5,
                started_at_s=s.t_s - 40.0,
                attitude_q=np.array([np.cos(np.radians(5)), np.sin(np.radians(5)), 0.0, 0.0]))
    base.update(kw)
    return dataclasses.replace(s, **base)


def test_glance_shows_height_clearance_speed_link_and_time_since_arming():
    s = _flying()
    g = glance_html(s, LinkQuality().update(s.link))
    assert _value(g, "glance-height") == "1.23 m" and _value(g, "glance-d") == "1.02 m"
    assert _value(g, "glance-speed") == "0.50 m/s" and f"({s.v_star_mps:.2f})" in g
    assert _value(g, "glance-loss") == "1.0 %" and _value(g, "glance-rtt") == "4 ms"
    assert _value(g, "glance-rates") == "1/2" and "LOCAL_POSITION_NED 4/10 Hz" in g
    assert _value(g, "glance-time") == "T+12.5 s"
    roll, pitch = roll_pitch_deg(s)
    assert abs(roll - 10.0) < 1e-6 and abs(pitch) < 1e-6
    assert "data-roll='10.0'" in attitude_svg((roll, pitch))
    assert _value(g, "glance-latency") == ABSENT  # no latency status in this snapshot
    lat = dataclasses.replace(s, video_latency_measured=True, excitation="done after 3.5 s: confident",
                              video_latency_status="measured 146 ms ± 1.4 ms (configured 80 ms)")
    g2 = glance_html(lat, LinkQuality().update(s.link))
    assert _value(g2, "glance-latency") == "measured 146 ms ± 1.4 ms (configured 80 ms)"
    assert "excitation done after 3.5 s: confident" in g2


def test_glance_shows_dashes_for_what_is_not_known_or_not_valid():
    landed = _flying(velocity_ned=None, attitude_q=None, armed_at_s=None,
                     link=LinkHealth(0.0, True, 0.3))
    landed = dataclasses.replace(
        landed, observations=observe(height_m=None, status=VehicleStatus(50.0, FlightMode.LAND, False, 0, 3)),
        state=FlightState.READY)
    landed = snapshot(FlightState.READY, landed.observations, d_m=150.0)
    landed = dataclasses.replace(landed, started_at_s=landed.t_s - 3.0)
    g = glance_html(landed, LinkQuality().update(landed.link))
    for tid in ("glance-height", "glance-d", "glance-speed", "glance-loss", "glance-rtt"):
        assert _value(g, tid) == ABSENT, tid
    assert "150" not in g and _value(g, "glance-time") == "start+3.0 s"
    stale = _flying(observations=observe(telemetry_age_s=5.0))
    assert _value(glance_html(stale, LinkQuality().update(stale.link)), "glance-speed") == ABSENT
    assert roll_pitch_deg(stale) is None and ABSENT in attitude_svg(None)


def test_glance_shows_the_commanded_thrust_and_tilt_only_while_commanding():
    s = _flying(command_mode=CommandMode.FOLLOW, thrust_n=13.24, tilt_deg=4.06)
    g = glance_html(s, LinkQuality().update(s.link))
    assert _value(g, "glance-thrust") == "13.2 N" and _value(g, "glance-tilt") == "4.1°"
    assert "(follow)" in g
    # not streaming (the snapshot has no thrust and tilt then): dashes, and no mode
    idle = _flying(command_mode=CommandMode.NONE, thrust_n=None, tilt_deg=None)
    c = command_text(idle)
    assert _value(c, "glance-thrust") == ABSENT and _value(c, "glance-tilt") == ABSENT
    assert "(" not in c and "N<" not in c
    bad = _flying(command_mode=CommandMode.FOLLOW, thrust_n=float("nan"), tilt_deg=float("inf"))
    assert _value(command_text(bad), "glance-thrust") == ABSENT
    assert _value(command_text(bad), "glance-tilt") == ABSENT


def test_link_loss_is_the_recent_window_not_since_connecting():
    q = LinkQuality(window_s=5.0)

    def h(t, seen, lost):
        return LinkHealth(t, True, 0.1, packets_seen=seen, packets_lost=lost)

    assert q.update(h(0.0, 1000, 100)).loss == 100 / 1100  # first: since connecting
    q.update(h(3.0, 1300, 100))
    assert q.update(h(6.0, 1600, 100)).loss == 0.0  # against t = 0: the 100 lost before it are out
    assert q.update(h(7.0, 1700, 200)).loss == 100 / 800  # still against t = 0 (t = 3 is too recent)
    assert q.update(h(9.0, 1900, 200)).loss == 100 / 700  # against t = 3: 600 seen, 100 lost since
    assert LinkQuality().update(LinkHealth(0.0, True, 0.1)).loss is None  # no sequence numbers


def test_watch_only_tab_has_every_control_disabled_with_the_reason():
    s = _flying()
    v = buttons_view(s, Access.WATCH)
    assert set(v) >= {"arm", "disarm", "takeoff", "engage", "disengage", "apply_sp", "apply_gains",
                      "abort", "take"}
    assert all(b.disabled and b.hint == WATCH_HINT for b in v.values())
    u = buttons_view(s, Access.UNLOCKED, controller=7)
    assert not u["abort"].disabled and not u["take"].disabled
    assert u["arm"].disabled and u["arm"].hint == "tab #7 has control: press 'Take control' first"


def test_controls_follow_the_state_in_the_controlling_tab():
    ready = snapshot(FlightState.READY, observe(status=VehicleStatus(50.0, FlightMode.GUIDED, False, 0, 3)))
    v = buttons_view(ready, Access.CONTROL)
    assert not v["arm"].disabled
    assert v["disarm"].disabled and v["disarm"].hint == "the vehicle is not armed"
    assert v["disengage"].disabled and "not following" in v["disengage"].hint
    assert v["takeoff"].disabled and v["engage"].disabled and not v["abort"].disabled
    assert v["excite"].disabled and "only in HOVER" in v["excite"].hint  # the latency excitation
    following = buttons_view(_flying(), Access.CONTROL)
    assert following["arm"].disabled and "cannot arm: state is FOLLOWING" in following["arm"].hint
    assert not following["disarm"].disabled and not following["disengage"].disabled


def test_message_log_takes_in_new_events_once_with_severity_and_relative_times():
    log = MessageLog()
    s0 = _flying()
    t = s0.t_s
    tr = (Transition(t - 12.5, FlightState.READY, FlightState.ARMED, "vehicle armed"),)
    text = StatusText(t - 30.0, 6, "EKF3 IMU0 initialised")
    fs_old = FailsafeEvent(t - 20.0, FailsafeKind.VIDEO_STALE, "LAND", "old one")
    s1 = dataclasses.replace(s0, transitions=tr, vehicle_messages=(text,), failsafes=(fs_old,))
    assert log.ingest(s1) == []  # the first snapshot's failsafes are only listed
    assert log.total == 3
    assert log.ingest(s1) == [] and log.total == 3  # nothing new: nothing added twice
    fs = FailsafeEvent(t - 1.0, FailsafeKind.VIDEO_STALE, "LAND", "no frame for 0.6 s")
    crit = StatusText(t - 0.5, 2, "Crash: Disarming")
    tr2 = (*tr, Transition(t - 0.9, FlightState.FOLLOWING, FlightState.LANDING, "video stale"))
    s2 = dataclasses.replace(s1, transitions=tr2, vehicle_messages=(text, crit), failsafes=(fs_old, fs))
    assert log.ingest(s2) == [fs]
    assert log.total == 6
    html = log.html()
    entries = re.findall(r"data-severity='(\d)'", html)
    assert entries[0] == "2" and "Crash: Disarming" in html  # newest first
    assert "T+11.5 s" in html and "failsafe video_stale: no frame for 0.6 s → LAND" in html
    assert "start+10.0 s" in html  # before arming: relative to the start
    assert f"color:{panels.RED}" in html and f"color:{panels.AMBER}" in html
    assert "overflow-y:auto" in html


def test_failsafe_notice_and_alerts_give_times_relative_to_arming():
    s = _flying()
    f = FailsafeEvent(s.t_s - 2.0, FailsafeKind.VIDEO_STALE, "LAND", "no frame")
    title, _ = panels.failsafe_notice(f, s)
    assert title == "FAILSAFE: video_stale (T+10.5 s)"
    assert "at T+10.5 s" in panels.alerts_html(dataclasses.replace(s, failsafes=(f,)))


def test_speed_plot_has_ground_speed_and_v_star():
    h = History(8)
    h.add(_flying())
    h.add(dataclasses.replace(_flying(), t_s=_flying().t_s + 1.0, velocity_ned=None))
    rows = h.window(1e9)
    assert rows[0, SPEED] == 0.5 and np.isnan(rows[1, SPEED])
    assert np.all(rows[:, V_STAR] == _flying().v_star_mps)


def test_the_reasons_are_written_beside_the_buttons():
    """viser 1.1.1 renders no tooltip on a button: the reasons must be visible text."""
    from web.buttons import reasons_html
    from web.controls import FLIGHT, TUNING

    watch = reasons_html(buttons_view(_flying(), Access.WATCH), FLIGHT, "why")
    assert "disabled (all controls): " + WATCH_HINT in watch.replace("&#x27;", "'")
    other = reasons_html(buttons_view(_flying(), Access.UNLOCKED, controller=3), FLIGHT, "why")
    assert "Arm, Disarm, Take off, Measure latency, Engage, Disengage" in other
    assert "tab #3 has control" in other
    ready = snapshot(FlightState.READY, observe(status=VehicleStatus(50.0, FlightMode.GUIDED, False, 0, 3)))
    mine = reasons_html(buttons_view(ready, Access.CONTROL), FLIGHT, "why")
    assert "<b>Disarm</b>: the vehicle is not armed" in mine and "<b>Take off</b>: take-off not ready" in mine
    assert "<b>Arm</b>" not in mine
    assert reasons_html(buttons_view(ready, Access.CONTROL), TUNING, "why") == ""
