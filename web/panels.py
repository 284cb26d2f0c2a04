"""Text panels of the dashboard: pure functions from an :class:`AppSnapshot` to small HTML blocks.

Kept free of viser so they are cheap to test and to call: the dashboard only re-sends a block when
its text changed.
"""

from __future__ import annotations

import math
from html import escape
from typing import Any

from groundstation.flight.fsm import AIRBORNE, FlightState
from groundstation.flight.snapshot import AppSnapshot

GREEN = "#2f9e44"
RED = "#e03131"
AMBER = "#f08c00"
GREY = "#868e96"
BLUE = "#1971c2"

STATE_COLOUR = {
    FlightState.DISCONNECTED: RED,
    FlightState.CONNECTED: AMBER,
    FlightState.READY: GREEN,
    FlightState.ARMED: AMBER,
    FlightState.TAKEOFF: BLUE,
    FlightState.HOVER: BLUE,
    FlightState.FOLLOWING: GREEN,
    FlightState.HOLD: AMBER,
    FlightState.CLIMB: AMBER,
    FlightState.LANDING: AMBER,
    FlightState.ABORTED: RED,
    FlightState.DISARMED: GREY,
}


def badge(text: str, colour: str, test_id: str = "") -> str:
    tid = f' data-testid="{test_id}"' if test_id else ""
    return (
        f'<span{tid} style="background:{colour};color:white;border-radius:4px;'
        f'padding:1px 6px;font-weight:600">{escape(text)}</span>'
    )


def _rows(rows: list[tuple[str, str]]) -> str:
    body = "".join(
        f"<tr><td style='color:{GREY};padding-right:8px'>{escape(k)}</td><td>{v}</td></tr>"
        for k, v in rows
    )
    return f"<table style='font-size:0.85em;border-collapse:collapse'>{body}</table>"


ABSENT = "—"
"""what is shown for a value that is not known or not valid: never a number"""


def _num(v: float | None, fmt: str = ".2f", unit: str = "") -> str:
    if v is None or not math.isfinite(v):
        return ABSENT
    return f"{v:{fmt}}{(' ' + unit) if unit else ''}"


def _age(v: float) -> str:
    return "never" if not math.isfinite(v) or v > 1e6 else f"{v:.1f} s"


def waiting_html() -> str:
    return (
        f"<div>{badge('WAITING', GREY, 'state')} no snapshot from the flight application yet</div>"
    )


def status_html(s: AppSnapshot, control: str) -> str:
    colour = STATE_COLOUR.get(s.state, GREY)
    mode = s.vehicle_mode.value if s.vehicle_mode is not None else ABSENT
    armed = badge("ARMED", RED, "armed") if s.armed else badge("disarmed", GREY, "armed")
    rows = [
        (
            "state",
            f"{badge(s.state.value, colour, 'state')} <small>{escape(s.state_reason)}</small>",
        ),
        ("vehicle mode", f'<b data-testid="vehicle-mode">{escape(mode)}</b>'),
        ("armed", armed),
        ("commanding", escape(s.command_mode.value)),
        ("link / video", health_text(s)),
        ("battery", battery_text(s.battery)),
        ("control", control),
    ]
    return _rows(rows)


def health_text(s: AppSnapshot) -> str:
    """One line for a glance: heartbeat age, round trip, video rate and latency."""
    h, v = s.link, s.video
    hb = h.heartbeat_age_s
    hb_colour = GREEN if hb < 1.5 else (AMBER if hb < 3.0 else RED)
    fps_colour = GREEN if v.connected and v.fps >= 20.0 else (AMBER if v.fps >= 10.0 else RED)
    rtt = "" if h.rtt_s is None else f", RTT {h.rtt_s * 1e3:.0f} ms"
    return (
        f"<span style='color:{hb_colour}'>heartbeat {_age(hb)}</span>{rtt} · "
        f"<span style='color:{fps_colour}'>{v.fps:.0f} fps</span>, "
        f"latency {s.video_latency_s * 1e3:.0f} ms"
    )


def failsafe_notice(f: Any, s: AppSnapshot | None = None) -> tuple[str, str]:
    """(title, body) of the notification shown in every tab when a failsafe fires."""
    when = "" if s is None else f" ({rel_time(f.t_s, s)})"
    return f"FAILSAFE: {f.kind.value}{when}", f"{f.reason} → {f.action}"


def rel_time(t_s: float, s: AppSnapshot) -> str:
    """A ground time as the operator counts it: "T+12.3 s" after the (latest) arming, else
    "start+4.0 s" after the flight application started; the raw clock only without either."""
    if s.armed_at_s is not None and t_s >= s.armed_at_s:
        return f"T+{t_s - s.armed_at_s:.1f} s"
    if s.started_at_s is not None:
        return f"start+{t_s - s.started_at_s:.1f} s"
    return f"{t_s:.1f} s"


def battery_text(b: Any) -> str:
    if b is None:
        return ABSENT
    parts = [f"{b.voltage_v:.2f} V"]
    if getattr(b, "current_a", -1.0) >= 0:
        parts.append(f"{b.current_a:.1f} A")
    if getattr(b, "remaining_pct", -1.0) >= 0:
        pct = b.remaining_pct
        colour = RED if pct < 20 else (AMBER if pct < 40 else GREEN)
        parts.append(f"<span style='color:{colour}'>{pct:.0f} %</span>")
    return " · ".join(parts)


def link_html(s: AppSnapshot) -> str:
    h = s.link
    hb_colour = GREEN if h.heartbeat_age_s < 1.5 else (AMBER if h.heartbeat_age_s < 3.0 else RED)
    top = sorted(h.rates_hz.items(), key=lambda kv: -kv[1])[:6]
    rates = ", ".join(f"{escape(k)} {v:.0f}" for k, v in top) or ABSENT
    rows = [
        (
            "heartbeat",
            f"<span style='color:{hb_colour}'>{_age(h.heartbeat_age_s)} ago</span>"
            + ("" if h.connected else f" {badge('LINK DOWN', RED)}"),
        ),
        ("last message", _age(h.message_age_s) + " ago"),
        ("rates (Hz)", f"<small>{rates}</small>"),
        ("round trip", _num(None if h.rtt_s is None else h.rtt_s * 1e3, ".1f", "ms")),
        ("clock offset", _num(h.clock_offset_s, ".4f", "s")),
        (
            "messages",
            f"{h.messages_received} ({h.invalid_messages} invalid, {h.bad_bytes} bad bytes, "
            f"{h.counters.get('duplicates', 0)} duplicates)",
        ),
        ("targets sent", str(h.targets_sent)),
    ]
    return _rows(rows)


def video_html(s: AppSnapshot) -> str:
    v = s.video
    conf = s.video_latency_confidence
    lat = f"{s.video_latency_s * 1e3:.0f} ms" + (
        "" if conf is None else f" (confidence {conf:.2f})"
    )
    rows = [
        ("fps", _num(v.fps, ".1f") + ("" if v.connected else f" {badge('NO VIDEO', RED)}")),
        ("frames", f"{v.frames} received, {s.frames_processed} processed"),
        ("drops / stalls", f"{v.dropped} / {v.stalls} (reconnects {v.reconnects})"),
        ("last frame", f"{_age(v.last_frame_age_s)} ago"),
        ("latency", lat),
    ]
    return _rows(rows)


def estimator_html(s: AppSnapshot) -> str:
    e = s.estimate
    d_star = s.d_star_m
    if e is None:
        rows = [("estimate", "none yet")]
    else:
        ok = e.valid

        def v(x: float | None) -> float | None:
            return x if ok else None  # not valid: every value absent, never a number

        valid = (badge("valid", GREEN, "est-valid") if ok
                 else badge("not valid", AMBER, "est-valid") + f" <small>{escape(e.invalid_reason)}</small>")
        m = e.clearance_margin_m
        margin_colour = GREY if not ok else (RED if m < 0 else (AMBER if m < 0.3 else GREEN))
        d = _num(v(e.d_m), ".2f", "m")
        rows = [
            ("d (d*)", f'<span data-testid="est-d">{d}</span> ({d_star:.2f} m) {valid}'),
            ("ḋ", _num(v(e.d_dot_mps), "+.2f", "m/s")),
            ("w_x (ω*)", f"{_num(v(e.w_x), '+.3f')} ({s.omega_star:.3f}) 1/s"),
            ("w_z", _num(v(e.w_z), "+.3f", "1/s")),
            ("slope", f"{_num(v(e.slope_deg), '.1f')} ± {_num(v(e.slope_sigma_deg), '.1f')} °"),
            ("Lyapunov L (15)", _num(v(e.lyapunov), ".3g")),
            (
                "clearance margin",
                f"<span data-testid='est-margin' style='color:{margin_colour}'>"
                f"{_num(v(m), '+.2f', 'm')}</span>",
            ),
        ]
    rows += [
        # the command in force only (None while nothing is streamed: not the last one sent)
        ("thrust / tilt", f"<span data-testid='thrust-tilt'>{_num(s.thrust_n, '.2f', 'N')} / "
                          f"{_num(s.tilt_deg, '.1f', '°')}</span>"),
        ("hover throttle", _num(s.hover_throttle, ".3f")),
        ("velocity bias", escape(s.velocity_bias or "–")),
    ]
    if s.truth is not None:
        rows.append(("truth", truth_text(s.truth)))
    return _rows(rows)


def truth_text(truth: Any) -> str:
    parts = []
    c = getattr(truth, "clearance_m", None)
    if c is not None:
        parts.append(f"d {float(c):.2f} m")
    w = getattr(truth, "w_ned", None)
    if w is not None:
        parts.append(f"w ({float(w[0]):+.3f}, {float(w[2]):+.3f}) 1/s")
    if getattr(truth, "collided", False):
        parts.append(badge("COLLIDED", RED))
    return "<small>" + " · ".join(parts) + "</small>" if parts else ABSENT


def gains_html(s: AppSnapshot) -> str:
    ok = badge("inside (23)", GREEN) if s.region_ok else badge("OUTSIDE (23)", RED)
    return _rows(
        [
            ("in use", f"kP {s.kp:g}, kD {s.kd:g} (kD/kP {s.kd / s.kp:.3g}) {ok}"),
            ("region (23)", f"{s.region_lower:.4g} &lt; kD/kP &lt; {s.region_upper:.4g}"),
            (
                "set-points",
                f"ω* {s.omega_star:g} 1/s, v* {s.v_star_mps:g} m/s → d* {s.d_star_m:.2f} m",
            ),
        ]
    )


def alerts_html(s: AppSnapshot) -> str:
    """Pre-arm reasons, failsafes, failing pre-flight checks and flight log errors (the vehicle's
    messages are in the message log, :mod:`web.messages`)."""
    out = []
    failing = s.preflight.failing()
    if failing:
        items = "".join(f"<li>{escape(c.name)}: {escape(c.detail)}</li>" for c in failing)
        out.append(f"<div><b style='color:{AMBER}'>pre-flight not passed</b><ul>{items}</ul></div>")
    elif s.preflight.checks:
        out.append(f"<div>{badge('pre-flight OK', GREEN)}</div>")
    if s.flight_log is not None and not s.flight_log.ok:
        out.append(
            f"<div data-testid='flight-log'><b style='color:{RED}'>flight log</b> "
            f"{escape(s.flight_log.text())}</div>"
        )
    if s.prearm_reasons:
        items = "".join(f"<li>{escape(r)}</li>" for r in s.prearm_reasons[-5:])
        out.append(
            f"<div data-testid='prearm'><b style='color:{RED}'>pre-arm failures</b>"
            f"<ul>{items}</ul></div>"
        )
    if s.failsafes:
        items = "".join(
            f"<li><b>{escape(f.kind.value)}</b> at {rel_time(f.t_s, s)}: {escape(f.reason)} "
            f"→ {escape(f.action)}</li>"
            for f in reversed(s.failsafes[-5:])
        )
        out.append(
            f"<div data-testid='failsafes'><b style='color:{RED}'>failsafes</b>"
            f"<ul>{items}</ul></div>"
        )
    return "".join(out) or f"<div style='color:{GREY}'>no alerts</div>"


def preflight_html(s: AppSnapshot) -> str:
    if not s.preflight.checks:
        return f"<div style='color:{GREY}'>no checks yet</div>"
    rows = []
    for c in s.preflight.checks:
        mark = (
            badge("PASS", GREEN)
            if c.ok
            else badge("....", GREY)
            if c.ok is None
            else badge("FAIL" if c.critical else "WARN", RED if c.critical else AMBER)
        )
        rows.append((c.name, f"{mark} <small>{escape(c.detail)}</small>"))
    return _rows(rows)


def airborne(s: AppSnapshot | None) -> bool:
    return s is not None and s.state in AIRBORNE
