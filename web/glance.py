"""At a glance (issue 14 §3): the block beside ABORT that never scrolls away. Height above the
take-off point and the estimated clearance side by side, ground speed against the speed set-point,
roll and pitch (a small attitude indicator), the commanded thrust and tilt (only while a command is
streamed), the link's quality (packet loss from the MAVLink
sequence numbers, message rates against those requested, round trip) and the time since arming.

A value that is not known or not valid is "—", never a number. :class:`LinkQuality` owns the
previous link counters (the loss over the last seconds, not since connecting); the rest is pure.
No viser here.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from html import escape

from groundstation.core.frames import quat_to_euler
from groundstation.flight.snapshot import AppSnapshot
from groundstation.ports import LinkHealth
from web.panels import ABSENT, AMBER, GREEN, GREY, RED, STATE_COLOUR, badge, rel_time

TELEMETRY_FRESH_S = 1.0
"""a speed or an attitude older than this is not shown"""
RATE_OK = 0.8
"""a stream achieving less than this fraction of its requested rate counts as short"""
LOSS_AMBER, LOSS_RED = 0.02, 0.10


@dataclass(frozen=True)
class LinkQualityView:
    loss: float | None
    """fraction of the vehicle's frames lost over the window; None: not known"""
    streams: int
    """streams requested with a rate"""
    short: tuple[tuple[str, float, float], ...]
    """(name, achieved Hz, requested Hz) of the streams below RATE_OK of their request, worst first"""
    rtt_s: float | None


class LinkQuality:
    """The recent packet loss from successive :class:`LinkHealth` counters (``window_s``)."""

    def __init__(self, window_s: float = 5.0) -> None:
        self.window_s = window_s
        self._samples: deque[tuple[float, int, int]] = deque()

    def update(self, h: LinkHealth) -> LinkQualityView:
        loss: float | None = None
        if h.packets_lost is not None:
            q = self._samples
            if q and (h.packets_seen < q[-1][1] or h.packets_lost < q[-1][2]):
                q.clear()  # a new link: its counters started again
            q.append((h.t_s, h.packets_seen, h.packets_lost))
            while len(q) > 2 and h.t_s - q[1][0] >= self.window_s:
                q.popleft()
            t0, seen0, lost0 = q[0]
            seen, lost = h.packets_seen - seen0, h.packets_lost - lost0
            if len(q) == 1:
                seen, lost = h.packets_seen, h.packets_lost
            loss = lost / (seen + lost) if seen + lost > 0 else None
        short = []
        for name, want in h.requested_hz.items():
            if want <= 0:
                continue
            got = float(h.rates_hz.get(name, 0.0))
            if got < RATE_OK * want:
                short.append((name, got, float(want)))
        short.sort(key=lambda x: x[1] / x[2])
        n = sum(1 for w in h.requested_hz.values() if w > 0)
        return LinkQualityView(loss, n, tuple(short), h.rtt_s)


def _m(v: float | None, fmt: str = ".2f", unit: str = "m") -> str:
    return ABSENT if v is None or not math.isfinite(v) else f"{v:{fmt}} {unit}"


def height_m(s: AppSnapshot) -> float | None:
    """Height above the arming point (the vehicle's local position), None when unknown."""
    h = s.observations.height_m
    return None if h is None or not math.isfinite(h) else float(h)


def clearance_m(s: AppSnapshot) -> float | None:
    """The estimated clearance d, only while the estimate is valid."""
    e = s.estimate
    return float(e.d_m) if e is not None and e.valid and math.isfinite(e.d_m) else None


def ground_speed_mps(s: AppSnapshot) -> float | None:
    """Horizontal speed over the ground from the vehicle's velocity, only while it is fresh."""
    v = s.velocity_ned
    if v is None or not s.observations.telemetry_age_s <= TELEMETRY_FRESH_S:
        return None
    g = math.hypot(float(v[0]), float(v[1]))
    return g if math.isfinite(g) else None


def roll_pitch_deg(s: AppSnapshot) -> tuple[float, float] | None:
    q = s.attitude_q
    if q is None or not s.observations.telemetry_age_s <= TELEMETRY_FRESH_S:
        return None
    roll, pitch, _ = quat_to_euler(q)
    if not (math.isfinite(roll) and math.isfinite(pitch)):
        return None
    return math.degrees(roll), math.degrees(pitch)


def attitude_svg(rp: tuple[float, float] | None, size: int = 54) -> str:
    """An artificial horizon: the horizon line rolled by −roll and shifted by the pitch (1 px per
    degree at this size); grey and empty without an attitude."""
    r = size / 2
    if rp is None:
        body = f"<text x='{r}' y='{r + 4}' text-anchor='middle' fill='{GREY}' font-size='11'>{ABSENT}</text>"
        return (f"<svg data-testid='attitude' width='{size}' height='{size}'>"
                f"<circle cx='{r}' cy='{r}' r='{r - 1}' fill='#eee' stroke='{GREY}'/>{body}</svg>")
    roll, pitch = rp
    dy = max(-r, min(r, pitch * size / 60.0))
    ground = (f"<g transform='rotate({-roll:.1f} {r} {r}) translate(0 {dy:.1f})'>"
              f"<rect x='{-size}' y='{r}' width='{3 * size}' height='{2 * size}' fill='#a5673f'/>"
              f"<line x1='{-size}' y1='{r}' x2='{2 * size}' y2='{r}' stroke='white' stroke-width='1.5'/></g>")
    wings = (f"<line x1='{r - 14}' y1='{r}' x2='{r - 4}' y2='{r}' stroke='#f08c00' stroke-width='3'/>"
             f"<line x1='{r + 4}' y1='{r}' x2='{r + 14}' y2='{r}' stroke='#f08c00' stroke-width='3'/>")
    return (f"<svg data-testid='attitude' width='{size}' height='{size}' "
            f"data-roll='{roll:.1f}' data-pitch='{pitch:.1f}'>"
            f"<clipPath id='att-clip'><circle cx='{r}' cy='{r}' r='{r - 1}'/></clipPath>"
            f"<g clip-path='url(#att-clip)'><rect width='{size}' height='{size}' fill='#4dabf7'/>"
            f"{ground}</g>{wings}<circle cx='{r}' cy='{r}' r='{r - 1}' fill='none' stroke='{GREY}'/></svg>")


def link_text(q: LinkQualityView) -> str:
    """"loss 0.4 % · rates 6/6 · RTT 3 ms", each coloured by how good it is."""
    if q.loss is None:
        loss = f"loss <span data-testid='glance-loss'>{ABSENT}</span>"
    else:
        c = GREEN if q.loss < LOSS_AMBER else (AMBER if q.loss < LOSS_RED else RED)
        loss = f"loss <span data-testid='glance-loss' style='color:{c}'>{100 * q.loss:.1f} %</span>"
    ok = q.streams - len(q.short)
    c = GREEN if not q.short else (AMBER if ok >= q.streams / 2 else RED)
    rates = f"rates <span data-testid='glance-rates' style='color:{c}'>{ok}/{q.streams}</span>"
    if q.short:
        name, got, want = q.short[0]
        rates += f" <small>({escape(name)} {got:.0f}/{want:.0f} Hz)</small>"
    rtt = ABSENT if q.rtt_s is None else f"{q.rtt_s * 1e3:.0f} ms"
    return f"{loss} · {rates} · RTT <span data-testid='glance-rtt'>{rtt}</span>"


def command_text(s: AppSnapshot) -> str:
    """"command follow: thrust 13.2 N · tilt 4.1°"; the values "—" unless a command is streamed
    (the snapshot's thrust and tilt are None then: not the last one sent, long after)."""
    on = s.thrust_n is not None and s.tilt_deg is not None
    mode = f" <small>({escape(s.command_mode.value)})</small>" if on else ""
    thrust = _m(s.thrust_n, ".1f", "N")
    tilt = ABSENT if s.tilt_deg is None or not math.isfinite(s.tilt_deg) else f"{s.tilt_deg:.1f}°"
    return (f"command{mode}: thrust <span data-testid='glance-thrust'>{thrust}</span> · "
            f"tilt <span data-testid='glance-tilt'>{tilt}</span>")


def glance_html(s: AppSnapshot, q: LinkQualityView) -> str:
    """The block beside ABORT: state line, then the numbers an operator flies by."""
    colour = STATE_COLOUR.get(s.state, GREY)
    mode = s.vehicle_mode.value if s.vehicle_mode is not None else ABSENT
    armed = badge("ARMED", RED) if s.armed else badge("disarmed", GREY)
    since = (f" <small data-testid='glance-time'>{rel_time(s.t_s, s)}</small>"
             if s.armed_at_s is not None or s.started_at_s is not None else "")
    v = ground_speed_mps(s)
    big = "font-size:1.25em;font-weight:600"
    cell = "padding:0 10px 0 0;vertical-align:top"
    numbers = (
        f"<table style='border-collapse:collapse'><tr>"
        f"<td style='{cell}'><small style='color:{GREY}'>height (take-off)</small><br>"
        f"<span data-testid='glance-height' style='{big}'>{_m(height_m(s))}</span></td>"
        f"<td style='{cell}'><small style='color:{GREY}'>clearance d</small><br>"
        f"<span data-testid='glance-d' style='{big}'>{_m(clearance_m(s))}</span></td>"
        f"<td style='{cell}'><small style='color:{GREY}'>speed (v*)</small><br>"
        f"<span data-testid='glance-speed' style='{big}'>{_m(v, '.2f', 'm/s')}</span>"
        f" <small>({s.v_star_mps:.2f})</small></td>"
        f"<td rowspan='2'>{attitude_svg(roll_pitch_deg(s))}</td></tr></table>"
    )
    latency = (f"<div style='font-size:0.8em'>video latency <span data-testid='glance-latency' "
               f"style='color:{GREEN if s.video_latency_measured else GREY}'>"
               f"{escape(s.video_latency_status or ABSENT)}</span>"
               + (f" · excitation {escape(s.excitation)}" if s.excitation else "") + "</div>")
    return (f"<div>{badge(s.state.value, colour)} {escape(mode)} {armed}{since}</div>{numbers}"
            f"<div style='font-size:0.9em'>{command_text(s)}</div>"
            f"<div style='font-size:0.8em'>{link_text(q)}</div>{latency}")
