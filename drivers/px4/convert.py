"""MAVSDK 4.x (native binding) values → the core's samples, and connection-string translation."""

from __future__ import annotations

import json
import logging
import math
from typing import Any

import numpy as np

from drivers.transport import parse_url
from groundstation.core.types import (
    Arr,
    AttitudeSample,
    BatterySample,
    ImuSample,
    PositionSample,
    StatusText,
    VelocitySample,
)

log = logging.getLogger(__name__)


def _vec(*values: float) -> Arr:
    return np.array(values, dtype=float)


def mavsdk_url(url: str, default_baud: int = 57600) -> str:
    """A pymavlink/MAVProxy connection string in MAVSDK's syntax (MAVSDK URLs pass through)."""
    if "://" in url:
        return url
    ep = parse_url(url, default_baud)
    if ep.kind == "udpin":
        return f"udpin://{ep.host}:{ep.port}"
    if ep.kind == "udpout":
        return f"udpout://{ep.host}:{ep.port}"
    if ep.kind == "tcp":
        return f"tcpout://{ep.host}:{ep.port}"
    if ep.kind == "tcpin":
        return f"tcpin://{ep.host}:{ep.port}"
    if ep.kind == "serial":
        return f"serial://{ep.device}:{ep.baud}"
    raise ValueError(f"{url!r}: MAVSDK cannot open a {ep.kind} transport")


def severity_of(status_type: int) -> int:
    """MAVSDK StatusTextType (DEBUG 0 .. EMERGENCY 7) → MAV_SEVERITY (EMERGENCY 0 .. DEBUG 7)."""
    return 7 - int(status_type)


def attitude(q: Any, rates: Any, t_meas: float, t_recv: float) -> AttitudeSample:
    w = (_vec(rates.roll_rad_s, rates.pitch_rad_s, rates.yaw_rad_s) if rates is not None
         else np.zeros(3))
    return AttitudeSample(t_meas, t_recv, _vec(q.w, q.x, q.y, q.z), w)


def imu(m: Any, t_meas: float, t_recv: float) -> ImuSample:
    g, a = m.angular_velocity_frd, m.acceleration_frd
    return ImuSample(t_meas, t_recv, _vec(g.forward_rad_s, g.right_rad_s, g.down_rad_s),
                     _vec(a.forward_m_s2, a.right_m_s2, a.down_m_s2))


def velocity(v: Any, t_meas: float, t_recv: float) -> VelocitySample:
    return VelocitySample(t_meas, t_recv, _vec(v.north_m_s, v.east_m_s, v.down_m_s))


def position(p: Any, t_meas: float, t_recv: float) -> PositionSample:
    return PositionSample(t_meas, t_recv, _vec(p.north_m, p.east_m, p.down_m))


def battery(b: Any, t_recv: float) -> BatterySample:
    cur = b.current_battery_a if math.isfinite(b.current_battery_a) else -1.0
    rem = b.remaining_percent if math.isfinite(b.remaining_percent) else -1.0
    return BatterySample(t_recv, b.voltage_v, cur, rem)


def status_text(s: Any, t_recv: float) -> StatusText:
    return StatusText(t_recv, severity_of(int(s.type)), str(s.text))


def fields(msg: Any) -> dict[str, Any]:
    """The fields of a mavlink_direct MavlinkMessage (JSON); {} when unparsable."""
    try:
        out = json.loads(msg.fields_json)
    except (ValueError, TypeError):
        return {}
    return out if isinstance(out, dict) else {}


_log_installed = False


def route_mavsdk_logs() -> None:
    """Send MAVSDK's own log lines to Python logging (once per process) instead of stdout."""
    global _log_installed
    if _log_installed:
        return
    from mavsdk import LogLevel, log_subscribe

    mlog = logging.getLogger("mavsdk")
    levels = {LogLevel.DEBUG: logging.DEBUG, LogLevel.INFO: logging.INFO,
              LogLevel.WARN: logging.WARNING, LogLevel.ERROR: logging.ERROR}

    def handler(level: Any, message: str, file: str | None, line: int) -> bool:
        mlog.log(levels.get(level, logging.INFO), "%s", message)
        return True

    log_subscribe(handler)
    _log_installed = True
