"""The PX4 driver's telemetry: MAVSDK subscription callbacks turned into the core's samples, the
HEARTBEAT status, clock sync and liveness.

Owns the sample queue, the clock sync, the rate meter, the counters and the recent STATUSTEXT; the
callbacks run on MAVSDK's thread under :attr:`Px4Telemetry.lock`. A mode or arming change it sees is
marked ``commanded`` when it claims the expectation the commands part set (``PendingChange``); a
mode change is also told to ``on_mode_change`` (the offboard watchdog).
"""

from __future__ import annotations

import logging
import threading
from collections import deque
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from drivers.clocksync import ClockSync
from drivers.handover import take_all
from drivers.mavlink.codec import mav
from drivers.mavlink.modes import px4_mode
from drivers.pending import PendingChange
from drivers.px4 import convert
from drivers.rates import RateMeter
from groundstation.config.link import LinkConfig
from groundstation.core.gate import yaw_rad_of
from groundstation.core.plausibility import (
    Checked,
    PositionTrack,
    SensorBounds,
    check_sample,
    implausible_time,
)
from groundstation.core.types import (
    FlightMode,
    LandedState,
    LandedStateSample,
    StatusText,
    VehicleStatus,
)
from groundstation.ports import Clock, LinkEvent, LinkEventKind, LinkLost, LinkSample

if TYPE_CHECKING:
    from mavsdk.plugins.mavlink_direct.mavlink_direct import MavlinkDirect
    from mavsdk.plugins.telemetry.telemetry import Telemetry

log = logging.getLogger("drivers.px4.link")

Callback = Callable[[Any, float], None]
"""``callback(mavsdk_value, t_recv_s)``"""


class Px4Telemetry:
    """Subscriptions, their callbacks and the state they feed (see the module docstring)."""

    def __init__(self, clock: Clock, cfg: LinkConfig, *, pending_mode: PendingChange[FlightMode],
                 pending_arm: PendingChange[bool],
                 on_mode_change: Callable[[FlightMode], None]):
        self._clock = clock
        self._cfg = cfg
        self._pending_mode = pending_mode
        self._pending_arm = pending_arm
        self._on_mode_change = on_mode_change
        self.lock = threading.RLock()
        self.samples: deque[LinkSample] = deque(maxlen=100000)
        self.sync = ClockSync(cfg.timesync_window, cfg.reboot_backjump_s)
        self.meter = RateMeter(cfg.rate_window_s)
        self.counters = {"nonfinite": 0, "unknown_enum": 0, "out_of_order": 0, "callback_errors": 0,
                         "foreign_system": 0, "other_component": 0, "statustext": 0, "gate_violations": 0,
                         "implausible": 0}
        self.bounds = SensorBounds()
        """physical bounds: samples beyond them are dropped and counted ("implausible")"""
        self._positions = PositionTrack()
        self.heading_rad: float | None = None
        """ZYX yaw of the latest attitude (the output gate's safe hold keeps it)"""
        self.received = 0
        self.last_rx_s: float | None = None
        self.last_valid_s: float | None = None
        """ground time of the last callback whose data passed every check (the link's liveness)"""
        self.last_hb_s: float | None = None
        self.connected = False
        self._status: VehicleStatus | None = None
        self._texts: deque[StatusText] = deque(maxlen=64)
        self._rates: Any = None
        """the latest MAVSDK AngularVelocityBody (paired with the next quaternion)"""
        self._system_id: int | None = None
        self._next_ts_s = 0.0
        self._ts_burst = 5

    @property
    def status(self) -> VehicleStatus | None:
        return self._status

    # --- subscriptions (MAVSDK callback thread) -----------------------------------------------

    def subscribe(self, telemetry: Telemetry, direct: MavlinkDirect, system_id: int,
                  timesync_from_direct: bool = False) -> None:
        """Subscribe to the streams of the autopilot ``system_id`` (now connected). TIMESYNC
        replies come from the driver's tap (:meth:`on_raw_timesync`; see drivers/px4/tap.py), or
        with ``timesync_from_direct`` from mavlink_direct (which never delivers PX4 v1.15's)."""
        self._system_id = system_id
        g = self._guard
        telemetry.subscribe_attitude_angular_velocity_body(g(self._on_rates))
        telemetry.subscribe_attitude_quaternion(g(self._on_quaternion))
        telemetry.subscribe_imu(g(self._on_imu))
        telemetry.subscribe_velocity_ned(g(self._on_velocity))
        telemetry.subscribe_position_velocity_ned(g(self._on_posvel))
        telemetry.subscribe_battery(g(self._on_battery))
        telemetry.subscribe_status_text(g(self._on_text))
        telemetry.subscribe_landed_state(g(self._on_landed))
        direct.subscribe_message("HEARTBEAT", g(self._on_heartbeat))
        if timesync_from_direct:
            direct.subscribe_message("TIMESYNC", g(self._on_timesync))
        with self.lock:
            self.last_rx_s = self._clock.now()
            self.connected = True

    def _guard(self, fn: Callback) -> Callable[..., None]:
        def cb(data: Any, user_data: Any = None) -> None:
            t = self._clock.now()
            try:
                with self.lock:
                    self.last_rx_s = t
                    self.received += 1
                    if not self.connected:
                        self.connected = True
                        self.samples.append(LinkEvent(t, LinkEventKind.LINK_RESTORED))
                    refused = self._refused()
                    fn(data, t)
                    if self._refused() == refused:
                        self.last_valid_s = t
            except ValueError:
                self.counters["nonfinite"] += 1
            except Exception:  # a callback must never raise into MAVSDK
                self.counters["callback_errors"] += 1
                log.exception("MAVSDK callback failed")
        return cb

    def _refused(self) -> int:
        """Callbacks whose data was refused (the liveness counts none of them)."""
        c, sync = self.counters, self.sync
        return (c["nonfinite"] + c["unknown_enum"] + c["implausible"] + c["out_of_order"]
                + c["foreign_system"] + c["other_component"] + sync.stale_replies + sync.false_jumps)

    def _stamp(self, stream: str, t_us: int, t: float) -> float | None:
        if not t_us:
            return t
        if implausible_time(t_us * 1e-6, self.bounds) is not None:
            self.counters["implausible"] += 1
            return None
        before = self.sync.reboots
        out = self.sync.stamp(stream, t_us * 1e-6, t)
        if self.sync.reboots != before:
            self.samples.append(LinkEvent(t, LinkEventKind.VEHICLE_REBOOT,
                                          "vehicle time went backwards"))
            self._ts_burst = 5
            out = self.sync.stamp(stream, t_us * 1e-6, t)
        if out is None:
            self.counters["out_of_order"] += 1
        return out

    def _plausible(self, s: Checked) -> bool:
        """Within the physical bounds (``core.plausibility``); else counted ("implausible")."""
        why, self._positions = check_sample(s, self.bounds, self._positions)
        if why is None:
            return True
        self.counters["implausible"] += 1
        log.debug("dropped %s: %s", type(s).__name__, why)
        return False

    def _push(self, s: Checked) -> None:
        if self._plausible(s):
            self.samples.append(s)

    def _on_rates(self, r: Any, t: float) -> None:
        self._rates = r

    def _on_quaternion(self, q: Any, t: float) -> None:
        self.meter.tick("ATTITUDE", t)  # the application's name (link.METER_NAME)
        t_meas = self._stamp("attitude", int(q.timestamp_us), t)
        if t_meas is not None:
            a = convert.attitude(q, self._rates, t_meas, t)
            if self._plausible(a):
                self.heading_rad = yaw_rad_of(a.q_ned_frd)
                self.samples.append(a)

    def _on_imu(self, m: Any, t: float) -> None:
        self.meter.tick("HIGHRES_IMU", t)
        t_meas = self._stamp("imu", int(m.timestamp_us), t)
        if t_meas is not None:
            self._push(convert.imu(m, t_meas, t))

    def _untimed(self, t: float) -> float:
        rtt = self.sync.rtt_s
        return t - 0.5 * rtt if rtt is not None else t

    def _on_velocity(self, v: Any, t: float) -> None:
        self.meter.tick("GLOBAL_POSITION_INT", t)
        self._push(convert.velocity(v, self._untimed(t), t))

    def _on_posvel(self, pv: Any, t: float) -> None:
        self.meter.tick("LOCAL_POSITION_NED", t)
        tm = self._untimed(t)
        self._push(convert.position(pv.position, tm, t))
        self._push(convert.velocity(pv.velocity, tm, t))

    def _on_battery(self, b: Any, t: float) -> None:
        self.meter.tick("BATTERY_STATUS", t)
        self._push(convert.battery(b, t))

    def _on_landed(self, state: Any, t: float) -> None:
        """MAVSDK's LandedState has MAV_LANDED_STATE's numbers; another value is dropped, counted."""
        self.meter.tick("EXTENDED_SYS_STATE", t)
        try:
            landed = LandedState(int(state))
        except (ValueError, TypeError):
            self.counters["unknown_enum"] += 1
            return
        self.samples.append(LandedStateSample(t, landed))

    def _on_text(self, s: Any, t: float) -> None:
        st = convert.status_text(s, t)
        self.counters["statustext"] += 1
        self._texts.append(st)
        self.samples.append(st)

    def _on_heartbeat(self, msg: Any, t: float) -> None:
        if self._system_id is not None and msg.system_id != self._system_id:
            self.counters["foreign_system"] += 1
            return
        if msg.component_id != 1:
            self.counters["other_component"] += 1
            return
        f = convert.fields(msg)
        custom, base = int(f.get("custom_mode", 0)), int(f.get("base_mode", 0))
        self.meter.tick("HEARTBEAT", t)
        self.last_hb_s = t
        mode = px4_mode(custom)
        armed = bool(base & mav.MAV_MODE_FLAG_SAFETY_ARMED)
        st = VehicleStatus(t, mode, armed, custom, int(f.get("system_status", 0)))
        prev, self._status = self._status, st
        self.samples.append(st)
        if prev is None:
            return
        if prev.custom_mode != custom:
            commanded = self._pending_mode.claim(mode, t)
            self._on_mode_change(mode)
            self.samples.append(LinkEvent(t, LinkEventKind.MODE_CHANGED,
                                          f"{prev.mode.value} -> {mode.value}", mode, prev.mode,
                                          commanded))
        if prev.armed != armed:
            commanded = self._pending_arm.matches(armed, t)
            kind = LinkEventKind.ARMED if armed else LinkEventKind.DISARMED
            self.samples.append(LinkEvent(t, kind, "", mode, None, commanded))

    def on_raw_timesync(self, system_id: int, tc1: int, ts1: int, t_recv_s: float) -> None:
        """A TIMESYNC from the tap (any thread), through the same guard as MAVSDK's callbacks."""
        self._guard(lambda _data, t: self._timesync(system_id, tc1, ts1, t))(None)

    def _on_timesync(self, msg: Any, t: float) -> None:
        f = convert.fields(msg)
        self._timesync(int(msg.system_id), int(f.get("tc1", 0)), int(f.get("ts1", 0)), t)

    def _timesync(self, system_id: int, tc1: int, ts1: int, t: float) -> None:
        if self._system_id is not None and system_id != self._system_id:
            self.counters["foreign_system"] += 1
            return
        if tc1 != 0:
            before = self.sync.reboots
            self.sync.on_reply(tc1, ts1, t)
            if self.sync.reboots != before:
                self.samples.append(LinkEvent(t, LinkEventKind.VEHICLE_REBOOT,
                                              "vehicle clock jumped"))

    # --- the link's side (any thread) ---------------------------------------------------------

    def drain(self) -> list[LinkSample]:
        return take_all(self.samples)

    def texts_since(self, t: float) -> list[StatusText]:
        """STATUSTEXT received at or after ground time ``t``."""
        with self.lock:
            return [s for s in self._texts if s.t_recv_s >= t]

    def ensure_alive(self) -> None:
        if not self.connected:
            raise LinkLost("the autopilot is not answering (link lost)")

    def timesync_due(self, now: float) -> int | None:
        """``ts1`` (ns) of the TIMESYNC request to send now, None when none is due (a burst of
        fast requests after connecting or a reboot, then every ``timesync_period_s``, or
        ``timesync_drift_period_s`` while the vehicle's clock drifts)."""
        if now < self._next_ts_s or not self.connected:
            return None
        period = 0.1 if self._ts_burst > 0 else self._cfg.timesync_period_s
        if self.sync.drifting:  # SIH's lockstep clock slows down when PX4 lacks the CPU
            period = min(period, self._cfg.timesync_drift_period_s)
        self._ts_burst = max(0, self._ts_burst - 1)
        self._next_ts_s = now + period
        return self.sync.request(now)

    def check_link(self, now: float) -> None:
        """LINK_LOST once nothing arrived for ``link_timeout_s``."""
        with self.lock:
            if self.connected and self.last_rx_s is not None \
                    and now - self.last_rx_s > self._cfg.link_timeout_s:
                self.connected = False
                self.samples.append(LinkEvent(now, LinkEventKind.LINK_LOST,
                                              f"nothing from the autopilot for "
                                              f"{now - self.last_rx_s:.1f} s"))
