"""The PX4 driver's telemetry: MAVSDK subscription callbacks turned into the core's samples.

A mixin of :class:`drivers.px4.link.Px4Link`: the callbacks run on MAVSDK's thread and use the
link's state (its lock, sample queue, clock sync, rate meter, counters), set up in ``Px4Link``.
"""

from __future__ import annotations

import logging
from typing import Any

from drivers.mavlink.modes import MAV_MODE_FLAG_SAFETY_ARMED, px4_mode
from drivers.px4 import convert
from groundstation.core.types import FlightMode, VehicleStatus
from groundstation.ports import LinkEvent, LinkEventKind

log = logging.getLogger("drivers.px4.link")


class Px4Telemetry:
    """Subscriptions and their callbacks (see the module docstring)."""

    # state provided by Px4Link
    clock: Any
    telemetry: Any
    direct: Any
    _lock: Any
    _samples: Any
    _sync: Any
    _meter: Any
    _counters: Any
    _texts: Any
    _identity: Any
    _status: Any
    _pending_mode: Any
    _pending_arm: Any

    # --- subscriptions (MAVSDK callback thread) -----------------------------------------------

    def _guard(self, fn: Any) -> Any:
        def cb(data: Any, user_data: Any = None) -> None:
            t = self.clock.now()
            try:
                with self._lock:
                    self._last_rx_s = t
                    self._received += 1
                    if not self._connected:
                        self._connected = True
                        self._samples.append(LinkEvent(t, LinkEventKind.LINK_RESTORED))
                    fn(data, t)
            except ValueError:
                self._counters["nonfinite"] += 1
            except Exception:  # a callback must never raise into MAVSDK
                self._counters["callback_errors"] += 1
                log.exception("MAVSDK callback failed")
        return cb

    def _subscribe(self) -> None:
        tel = self.telemetry
        tel.subscribe_attitude_angular_velocity_body(self._guard(self._on_rates))
        tel.subscribe_attitude_quaternion(self._guard(self._on_quaternion))
        tel.subscribe_imu(self._guard(self._on_imu))
        tel.subscribe_velocity_ned(self._guard(self._on_velocity))
        tel.subscribe_position_velocity_ned(self._guard(self._on_posvel))
        tel.subscribe_battery(self._guard(self._on_battery))
        tel.subscribe_status_text(self._guard(self._on_text))
        self.direct.subscribe_message("HEARTBEAT", self._guard(self._on_heartbeat))
        self.direct.subscribe_message("TIMESYNC", self._guard(self._on_timesync))

    def _stamp(self, stream: str, t_us: int, t: float) -> float | None:
        if not t_us:
            return t
        before = self._sync.reboots
        out = self._sync.stamp(stream, t_us * 1e-6, t)
        if self._sync.reboots != before:
            self._samples.append(LinkEvent(t, LinkEventKind.VEHICLE_REBOOT,
                                           "vehicle time went backwards"))
            self._ts_burst = 5
            out = self._sync.stamp(stream, t_us * 1e-6, t)
        if out is None:
            self._counters["out_of_order"] += 1
        return out

    def _on_rates(self, r: Any, t: float) -> None:
        self._rates = r

    def _on_quaternion(self, q: Any, t: float) -> None:
        self._meter.tick("ATTITUDE_QUATERNION", t)
        t_meas = self._stamp("attitude", int(q.timestamp_us), t)
        if t_meas is not None:
            self._samples.append(convert.attitude(q, self._rates, t_meas, t))

    def _on_imu(self, m: Any, t: float) -> None:
        self._meter.tick("HIGHRES_IMU", t)
        t_meas = self._stamp("imu", int(m.timestamp_us), t)
        if t_meas is not None:
            self._samples.append(convert.imu(m, t_meas, t))

    def _untimed(self, t: float) -> float:
        rtt = self._sync.rtt_s
        return t - 0.5 * rtt if rtt is not None else t

    def _on_velocity(self, v: Any, t: float) -> None:
        self._meter.tick("GLOBAL_POSITION_INT", t)
        self._samples.append(convert.velocity(v, self._untimed(t), t))

    def _on_posvel(self, pv: Any, t: float) -> None:
        self._meter.tick("LOCAL_POSITION_NED", t)
        tm = self._untimed(t)
        self._samples.append(convert.position(pv.position, tm, t))
        self._samples.append(convert.velocity(pv.velocity, tm, t))

    def _on_battery(self, b: Any, t: float) -> None:
        self._meter.tick("BATTERY_STATUS", t)
        self._samples.append(convert.battery(b, t))

    def _on_text(self, s: Any, t: float) -> None:
        st = convert.status_text(s, t)
        self._counters["statustext"] += 1
        self._texts.append(st)
        self._samples.append(st)

    def _on_heartbeat(self, msg: Any, t: float) -> None:
        if self._identity is not None and msg.system_id != self._identity.system_id:
            self._counters["foreign_system"] += 1
            return
        if msg.component_id != 1:
            return
        f = convert.fields(msg)
        custom, base = int(f.get("custom_mode", 0)), int(f.get("base_mode", 0))
        self._meter.tick("HEARTBEAT", t)
        self._last_hb_s = t
        mode = px4_mode(custom)
        armed = bool(base & MAV_MODE_FLAG_SAFETY_ARMED)
        st = VehicleStatus(t, mode, armed, custom, int(f.get("system_status", 0)))
        prev, self._status = self._status, st
        self._samples.append(st)
        if prev is None:
            return
        if prev.custom_mode != custom:
            pm = self._pending_mode
            commanded = pm is not None and pm[0] is mode and t <= pm[1]
            if commanded:
                self._pending_mode = None
            if mode is not FlightMode.OFFBOARD:
                self._offboard_active = False
            self._samples.append(LinkEvent(t, LinkEventKind.MODE_CHANGED,
                                           f"{prev.mode.value} -> {mode.value}", mode, prev.mode,
                                           commanded))
        if prev.armed != armed:
            pa = self._pending_arm
            commanded = pa is not None and pa[0] == armed and t <= pa[1]
            kind = LinkEventKind.ARMED if armed else LinkEventKind.DISARMED
            self._samples.append(LinkEvent(t, kind, "", mode, None, commanded))

    def _on_timesync(self, msg: Any, t: float) -> None:
        f = convert.fields(msg)
        tc1, ts1 = int(f.get("tc1", 0)), int(f.get("ts1", 0))
        if tc1 != 0:
            before = self._sync.reboots
            self._sync.on_reply(tc1, ts1, t)
            if self._sync.reboots != before:
                self._samples.append(LinkEvent(t, LinkEventKind.VEHICLE_REBOOT,
                                               "vehicle clock jumped"))
