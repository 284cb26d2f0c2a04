"""A second, plain-pymavlink ground station on PX4's GCS link: PX4's own view of the vehicle.

    obs = Px4Observer(px4.gcs_url, MonotonicClock()).start()   # HEARTBEATs at 1 Hz from now on
    obs.wait(lambda o: o.pose() is not None, 10.0)
    pose = obs.pose()      # PX4's LOCAL_POSITION_NED + ATTITUDE_QUATERNION (50 Hz on this link)
    obs.clock_offset_s()   # ground - vehicle, from the stream's time_boot_ms (no TIMESYNC)
    obs.set_mode(main, sub)   # MAV_CMD_DO_SET_MODE, as QGroundControl sends it
    obs.stop()

What it is for: the real-PX4 tests compare the driver (MAVSDK on the offboard link) with an
independent witness (no MAVSDK, another link), and the camera renderer (:mod:`drivers.px4.camera`)
draws the view from PX4's own estimate of where the vehicle is (SIH has no camera).

PX4 sends STATUSTEXT on a link only once a GCS HEARTBEAT arrived there, and answers the first local
address that speaks (``drivers.px4.sitl``): the observer sends a HEARTBEAT at once.

Clock offset without TIMESYNC: every message stamped ``time_boot_ms`` was measured no later than it
was received, and truncation to the millisecond only makes the stamp earlier, so ``t_recv -
time_boot_ms`` is the offset plus a delay >= 0; its minimum over the last ``window_s`` (hundreds of
messages on loopback) is the offset within the smallest delay (< 1 ms here).
"""

from __future__ import annotations

import logging
import math
import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from groundstation.core.frames import quat_to_rot
from groundstation.ports import Clock

log = logging.getLogger(__name__)

MAV_LANDED_STATE_ON_GROUND = 1
MAV_SYS_STATUS_PREARM_CHECK = 0x10000000


@dataclass(frozen=True, slots=True)
class Px4Pose:
    """PX4's estimate (not the simulator's truth: SIH keeps that inside PX4)."""

    t_recv_s: float
    p_ned: NDArray[np.float64]
    """(3,) m, from the EKF origin (the take-off point)"""
    v_ned: NDArray[np.float64]
    """(3,) m/s"""
    q_ned_frd: NDArray[np.float64]
    """(4,) wxyz"""
    on_ground: bool
    """EXTENDED_SYS_STATE landed_state ON_GROUND (True until the first one arrives)"""

    @property
    def R_ned_frd(self) -> NDArray[np.float64]:  # noqa: N802 - the project's frame naming
        return quat_to_rot(self.q_ned_frd)


class Px4Observer:
    """See the module docstring. The reader thread owns the connection; the getters copy."""

    def __init__(self, url: str, clock: Clock, *, system_id: int = 254, window_s: float = 2.0):
        self.url = url
        self._clock = clock
        self._sysid = system_id
        self._window_s = window_s
        self._lock = threading.Lock()
        self._conn: Any = None
        self._thread: threading.Thread | None = None
        self._running = False
        self._last: dict[str, tuple[float, Any]] = {}
        self._landed: int | None = None
        self._offsets: deque[tuple[float, float]] = deque()
        self.texts: list[str] = []
        self.received = 0
        self.target_system: int | None = None
        self._truth_origin: tuple[float, float, float] | None = None

    def start(self) -> Px4Observer:
        from pymavlink import mavutil

        self._conn = mavutil.mavlink_connection(self.url, source_system=self._sysid,
                                                source_component=190, dialect="common")
        self._running = True
        self._heartbeat()
        self._thread = threading.Thread(target=self._run, name="px4-observer", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._running = False
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        if self._conn is not None:
            self._conn.close()
            self._conn = None

    def _heartbeat(self) -> None:
        from pymavlink.dialects.v20 import common as mav

        self._conn.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def _run(self) -> None:
        next_hb = self._clock.now() + 1.0
        while self._running:
            now = self._clock.now()
            if now >= next_hb:
                next_hb = now + 1.0
                self._heartbeat()
            try:
                msg = self._conn.recv_match(blocking=True, timeout=0.1)
            except OSError:  # the socket went away (stop, or PX4 gone on some platforms)
                continue
            if msg is None or msg.get_type() == "BAD_DATA":
                continue
            self._on_message(msg, self._clock.now())

    def _on_message(self, msg: Any, t: float) -> None:
        kind = msg.get_type()
        with self._lock:
            self.received += 1
            if kind == "HEARTBEAT" and msg.get_srcComponent() == 1 and msg.type != 6:
                self.target_system = msg.get_srcSystem()
            self._last[kind] = (t, msg)
            if kind == "EXTENDED_SYS_STATE":
                self._landed = int(msg.landed_state)
            elif kind == "STATUSTEXT":
                self.texts.append(str(msg.text))
            boot_ms = getattr(msg, "time_boot_ms", None)
            if boot_ms:
                self._offsets.append((t, t - boot_ms * 1e-3))
                while self._offsets and self._offsets[0][0] < t - self._window_s:
                    self._offsets.popleft()

    # --- PX4's view -------------------------------------------------------------------------------

    def last(self, kind: str) -> tuple[float, Any] | None:
        """(receive time, message) of the newest ``kind``."""
        with self._lock:
            return self._last.get(kind)

    def pose(self) -> Px4Pose | None:
        with self._lock:
            lp, aq = self._last.get("LOCAL_POSITION_NED"), self._last.get("ATTITUDE_QUATERNION")
            landed = self._landed
        if lp is None or aq is None:
            return None
        p, q = lp[1], aq[1]
        quat = np.array([q.q1, q.q2, q.q3, q.q4], dtype=float)
        n = float(np.linalg.norm(quat))
        if not math.isfinite(n) or n < 0.5:
            return None
        return Px4Pose(max(lp[0], aq[0]), np.array([p.x, p.y, p.z], dtype=float),
                       np.array([p.vx, p.vy, p.vz], dtype=float), quat / n,
                       landed in (None, MAV_LANDED_STATE_ON_GROUND))

    def truth_pose(self) -> Px4Pose | None:
        """SIH's true state (HIL_STATE_QUATERNION, sent on the SIH display link, UDP 19450 + N:
        ``Px4Sitl.sih_url``), in NED metres from the first one received (the vehicle at rest)."""
        st = self.last("HIL_STATE_QUATERNION")
        if st is None:
            return None
        t, m = st
        lat, lon, alt = m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3
        with self._lock:
            if self._truth_origin is None:
                self._truth_origin = (lat, lon, alt)
            lat0, lon0, alt0 = self._truth_origin
        r_m = 6378137.0
        p = np.array([math.radians(lat - lat0) * r_m,
                      math.radians(lon - lon0) * r_m * math.cos(math.radians(lat0)),
                      -(alt - alt0)])
        q = np.array(m.attitude_quaternion, dtype=float)
        n = float(np.linalg.norm(q))
        if not math.isfinite(n) or n < 0.5:
            return None
        v = np.array([m.vx, m.vy, m.vz], dtype=float) * 0.01
        return Px4Pose(t, p, v, q / n, bool(abs(p[2]) < 0.02 and float(np.linalg.norm(v)) < 0.05))

    def request_interval(self, msg_id: int, rate_hz: float) -> None:
        """MAV_CMD_SET_MESSAGE_INTERVAL on this link (three times: UDP)."""
        for _ in range(3):
            self._conn.mav.command_long_send(self.target_system or 1, 1, 511, 0, float(msg_id),
                                             1e6 / rate_hz, 0, 0, 0, 0, 0)

    def armable(self) -> bool:
        """SYS_STATUS reports the pre-arm checks passing (what MAVSDK's ``health.is_armable``
        reads)."""
        st = self.last("SYS_STATUS")
        return st is not None and bool(st[1].onboard_control_sensors_health
                                       & MAV_SYS_STATUS_PREARM_CHECK)

    def clock_offset_s(self) -> float | None:
        """ground - vehicle time now (module docstring), None before any stamped message: the
        lower envelope (the lowest of each 0.2 s, at its own time) over the window, a line through
        it evaluated at the newest message, so that a vehicle clock that drifts (SIH's ran 1.2 %
        slow here) is followed, not trailed by the window."""
        with self._lock:
            pts = list(self._offsets)
        if not pts:
            return None
        t_end = pts[-1][0]
        bins: dict[int, tuple[float, float]] = {}  # bin -> (offset, when) of its lowest
        for t, o in pts:
            k = int((t_end - t) / 0.2)
            if k not in bins or o < bins[k][0]:
                bins[k] = (o, t)
        if len(bins) < 3:
            return min(o for o, _ in bins.values())
        lows = np.array(list(bins.values()))
        _slope, icpt = np.polyfit(lows[:, 1] - t_end, lows[:, 0], 1)
        return float(icpt)

    def custom_mode(self) -> int | None:
        hb = self.last("HEARTBEAT")
        return None if hb is None else int(hb[1].custom_mode)

    # --- as a second GCS --------------------------------------------------------------------------

    def set_mode(self, main: int, sub: int = 0) -> None:
        """MAV_CMD_DO_SET_MODE with PX4's custom main/sub mode (three times: UDP)."""
        target = self.target_system or 1
        for _ in range(3):
            self._conn.mav.command_long_send(target, 1, 176, 0, 1.0, float(main), float(sub),
                                             0, 0, 0, 0)

    def param(self, name: str, timeout_s: float = 5.0) -> float:
        """A parameter read over this link (PARAM_REQUEST_READ, retried every 0.5 s); PX4 sends
        integers byte-wise in the float field, so this is for float parameters."""
        end = self._clock.now() + timeout_s
        while self._clock.now() < end:
            sent = self._clock.now()
            self._conn.mav.param_request_read_send(self.target_system or 1, 1, name.encode(), -1)
            while self._clock.now() < sent + 0.5:
                pv = self.last("PARAM_VALUE")
                if pv is not None and pv[0] >= sent and pv[1].param_id == name:
                    return float(pv[1].param_value)
                self._clock.sleep(0.02)
        raise TimeoutError(f"no PARAM_VALUE for {name} within {timeout_s:g} s")

    def wait(self, pred: Callable[[Px4Observer], bool], timeout_s: float, step_s: float = 0.05
             ) -> bool:
        end = self._clock.now() + timeout_s
        while self._clock.now() < end:
            if pred(self):
                return True
            self._clock.sleep(step_s)
        return pred(self)
