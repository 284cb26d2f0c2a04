"""PX4 over MAVSDK 4.x, the native binding (groundstation.ports.VehicleLink).

    link = Px4Link("udpin:0.0.0.0:14540", MonotonicClock(), cfg.link)   # or "udpin://0.0.0.0:14540"
    link.connect(); link.request_rates(cfg.link.rates_hz())
    setup = link.prepare_attitude_control()
    link.set_hover_throttle(setup.hover_throttle_param, m * g)
    link.send_attitude_target(cmd)   # before set_mode(OFFBOARD): PX4 needs the stream first
    link.set_mode(FlightMode.OFFBOARD)

MAVSDK brings its own MAVLink stack and threads; this driver adds one housekeeping thread (10 Hz):
TIMESYNC exchanges (through the mavlink_direct plugin; the offset maps the telemetry's
``timestamp_us`` to ground time), link-loss detection, and the offboard watchdog. MAVSDK repeats the
last offboard setpoint at 20 Hz by itself, which would hide a stalled application from PX4's
COM_OF_LOSS_T failsafe; so when no target came for ``cfg.px4_target_stale_s`` the watchdog stops
offboard (``Offboard.stop()``: PX4 switches to Hold) and reports a MODE_CHANGED event with
``commanded`` False. Real time only (MAVSDK runs on the wall clock); lockstep runs use ArduPilot.
"""

from __future__ import annotations

import logging
import math
import threading
from collections import deque
from collections.abc import Mapping
from typing import Any

import numpy as np

from drivers.clocksync import ClockSync
from drivers.px4 import convert
from drivers.px4.commands import Px4Commands
from drivers.px4.params import Px4Params
from drivers.px4.telemetry import Px4Telemetry
from drivers.rates import RateMeter
from groundstation.config.link import LinkConfig
from groundstation.core.frames import quat_to_euler
from groundstation.core.types import AttitudeCommand, FlightMode, StatusText, VehicleStatus
from groundstation.ports import (
    AutopilotKind,
    Clock,
    CommandRejected,
    LinkEvent,
    LinkEventKind,
    LinkHealth,
    LinkLost,
    LinkSample,
    MessageTap,
    VehicleIdentity,
)

log = logging.getLogger(__name__)

#: our stream names → the MAVSDK rate setter (and the MAVLink message it requests)
RATE_SETTERS = {
    "ATTITUDE_QUATERNION": "set_rate_attitude_quaternion",
    "ATTITUDE": "set_rate_attitude_quaternion",
    "HIGHRES_IMU": "set_rate_imu", "SCALED_IMU": "set_rate_scaled_imu",
    "RAW_IMU": "set_rate_raw_imu",
    "LOCAL_POSITION_NED": "set_rate_position_velocity_ned",
    "GLOBAL_POSITION_INT": "set_rate_velocity_ned", "BATTERY_STATUS": "set_rate_battery",
    "SYS_STATUS": "set_rate_battery",
}
#: our stream names → the name the rate meter counts (one per MAVSDK subscription)
METER_NAME = {"ATTITUDE": "ATTITUDE_QUATERNION", "SYS_STATUS": "BATTERY_STATUS"}


class Px4Link(Px4Telemetry, Px4Commands, Px4Params):
    kind = AutopilotKind.PX4

    def __init__(self, url: str, clock: Clock, cfg: LinkConfig | None = None):
        self.cfg = cfg or LinkConfig()
        self.clock = clock
        self.url = convert.mavsdk_url(url, self.cfg.baud)
        self._lock = threading.RLock()
        self._samples: deque[LinkSample] = deque(maxlen=100000)
        self._sync = ClockSync(self.cfg.timesync_window, self.cfg.reboot_backjump_s)
        self._meter = RateMeter(self.cfg.rate_window_s)
        self._counters = {"nonfinite": 0, "out_of_order": 0, "callback_errors": 0,
                          "foreign_system": 0, "statustext": 0}
        self._texts: deque[StatusText] = deque(maxlen=64)
        self._status: VehicleStatus | None = None
        self._identity: VehicleIdentity | None = None
        self._rates: Any = None
        self._hover: tuple[float, float] | None = None
        self._requested: dict[str, float] = {}
        self._pending_mode: tuple[FlightMode, float] | None = None
        self._pending_arm: tuple[bool, float] | None = None
        self._last_rx_s: float | None = None
        self._last_hb_s: float | None = None
        self._connected = False
        self._targets_sent = 0
        self._last_target_s: float | None = None
        self._offboard_active = False
        self._watchdog_stops = 0
        self._received = 0
        self._sdk: Any = None
        self._system: Any = None
        self._thread: threading.Thread | None = None
        self._running = False
        self._next_ts_s = 0.0
        self._ts_burst = 5
        self._int_params: set[str] = set()

    # --- connection ---------------------------------------------------------------------------

    def connect(self, timeout_s: float | None = None) -> VehicleIdentity:
        from mavsdk import ComponentType, Configuration, Mavsdk
        from mavsdk.plugins.action.action import Action
        from mavsdk.plugins.mavlink_direct.mavlink_direct import MavlinkDirect
        from mavsdk.plugins.offboard.offboard import Offboard
        from mavsdk.plugins.param.param import Param
        from mavsdk.plugins.telemetry.telemetry import Telemetry

        timeout = self.cfg.connect_timeout_s if timeout_s is None else timeout_s
        convert.route_mavsdk_logs()
        conf = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        conf.system_id = self.cfg.system_id
        conf.component_id = self.cfg.component_id
        self._sdk = Mavsdk(conf)
        result = self._sdk.add_any_connection(self.url)
        if int(result) != 0:  # ConnectionResult.SUCCESS
            raise LinkLost(f"MAVSDK cannot open {self.url}: {result!r}")
        system = self._sdk.first_autopilot(timeout)
        if system is None:
            self._sdk.destroy()
            self._sdk = None
            raise LinkLost(f"no PX4 autopilot within {timeout:.1f} s on {self.url}")
        self._system = system
        self.telemetry = Telemetry(system)
        self.action = Action(system)
        self.param = Param(system)
        self.offboard = Offboard(system)
        self.direct = MavlinkDirect(system)
        self._subscribe()
        now = self.clock.now()
        self._last_rx_s = now
        self._connected = True
        ap = system.autopilot_type()
        autopilot = {1: AutopilotKind.PX4, 2: AutopilotKind.ARDUPILOT}.get(int(ap),
                                                                         AutopilotKind.OTHER)
        self._identity = VehicleIdentity(int(system.get_system_id()), 1, autopilot, 2,
                                         self._firmware(system))
        self._running = True
        self._thread = threading.Thread(target=self._housekeeping, name="px4-link", daemon=True)
        self._thread.start()
        deadline = self.clock.now() + min(2.0, timeout)
        while self._status is None and self.clock.now() < deadline:
            self.clock.sleep(0.02)
        log.info("connected: %s", self._identity)
        return self._identity

    @staticmethod
    def _firmware(system: Any) -> str:
        try:
            from mavsdk.plugins.info.info import Info

            v = Info(system).get_version()
            return f"{v.flight_sw_major}.{v.flight_sw_minor}.{v.flight_sw_patch}"
        except Exception:  # InfoError: AUTOPILOT_VERSION not (yet) received
            return ""

    def close(self) -> None:
        self._running = False
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        if self._sdk is not None:
            self._sdk.destroy()
            self._sdk = None

    @property
    def identity(self) -> VehicleIdentity | None:
        return self._identity

    def set_message_tap(self, tap: MessageTap | None) -> None:
        """MAVSDK gives no raw bytes on UDP/TCP links: the tap is never called."""

    def _need(self) -> None:
        if self._system is None:
            raise LinkLost("not connected: call connect() first")
        if not self._connected:
            raise LinkLost("the autopilot is not answering (link lost)")

    # --- housekeeping thread ------------------------------------------------------------------

    def _housekeeping(self) -> None:
        while self._running:
            try:
                self._tick(self.clock.now())
            except Exception:  # keep the watchdog alive whatever happens
                log.exception("px4 housekeeping")
            self.clock.sleep(0.05)

    def _tick(self, now: float) -> None:
        if now >= self._next_ts_s and self._connected:
            period = 0.1 if self._ts_burst > 0 else self.cfg.timesync_period_s
            self._ts_burst = max(0, self._ts_burst - 1)
            self._next_ts_s = now + period
            self._send_direct("TIMESYNC", {"tc1": 0, "ts1": self._sync.request(now)})
        with self._lock:
            if self._connected and self._last_rx_s is not None \
                    and now - self._last_rx_s > self.cfg.link_timeout_s:
                self._connected = False
                self._samples.append(LinkEvent(now, LinkEventKind.LINK_LOST,
                                               f"nothing from the autopilot for "
                                               f"{now - self._last_rx_s:.1f} s"))
            stale = (self._offboard_active and self._last_target_s is not None
                     and now - self._last_target_s > self.cfg.px4_target_stale_s)
        if stale:
            self._offboard_active = False
            self._watchdog_stops += 1
            log.warning("no attitude target for %.2f s: stopping offboard",
                        now - (self._last_target_s or now))
            try:
                self.offboard.stop()
            except Exception as exc:  # OffboardError: the vehicle decides (COM_OF_LOSS_T)
                log.warning("offboard stop: %s", exc)

    def _send_direct(self, name: str, fields: Mapping[str, Any]) -> None:
        import json

        from mavsdk.plugins.mavlink_direct.mavlink_direct import MavlinkMessage

        ident = self._identity
        msg = MavlinkMessage(message_name=name, system_id=self.cfg.system_id,
                             component_id=self.cfg.component_id,
                             target_system_id=ident.system_id if ident else 1,
                             target_component_id=1, fields_json=json.dumps(dict(fields)))
        try:
            self.direct.send_message(msg)
        except Exception as exc:  # MavlinkDirectError: nothing to do but count
            self._counters["callback_errors"] += 1
            log.debug("mavlink_direct %s: %s", name, exc)

    def _command_long(self, command: int, params: list[float], timeout_s: float) -> int | None:
        """A COMMAND_LONG through mavlink_direct (MAVSDK retransmits); the MAV_RESULT or None."""
        import json

        from mavsdk.plugins.mavlink_direct.mavlink_direct import MavlinkMessage

        ident = self._identity
        p = (list(params) + [0.0] * 7)[:7]
        f = {"target_system": ident.system_id if ident else 1, "target_component": 1,
             "command": int(command), "confirmation": 0}
        f.update({f"param{i + 1}": float(v) for i, v in enumerate(p)})
        msg = MavlinkMessage(message_name="COMMAND_LONG", system_id=self.cfg.system_id,
                             component_id=self.cfg.component_id,
                             target_system_id=f["target_system"], target_component_id=1,
                             fields_json=json.dumps(f))
        try:
            ack = self.direct.send_command(msg)
        except Exception as exc:  # no final ACK
            log.debug("command %d: %s", command, exc)
            return None
        return int(convert.fields(ack).get("result", -1))

    # --- telemetry ----------------------------------------------------------------------------

    def poll(self) -> list[LinkSample]:
        out: list[LinkSample] = []
        pop = self._samples.popleft
        try:
            while True:
                out.append(pop())
        except IndexError:
            pass
        return out

    def request_rates(self, rates_hz: Mapping[str, float]) -> dict[str, bool]:
        self._need()
        out = {}
        for name, hz in rates_hz.items():
            setter = RATE_SETTERS.get(name)
            if setter is None:
                out[name] = False
                continue
            try:
                getattr(self.telemetry, setter)(float(hz))
                out[name] = True
                self._requested[METER_NAME.get(name, name)] = float(hz)
            except Exception as exc:  # TelemetryError
                log.warning("rate %s: %s", name, exc)
                out[name] = False
        return out

    # --- targets ------------------------------------------------------------------------------

    def set_hover_throttle(self, hover_throttle: float, hover_thrust_n: float) -> None:
        if not (0.0 < hover_throttle < 1.0 and hover_thrust_n > 0.0):
            raise ValueError(f"bad hover map: throttle {hover_throttle}, thrust {hover_thrust_n} N")
        self._hover = (float(hover_throttle), float(hover_thrust_n))

    def send_attitude_target(self, cmd: AttitudeCommand) -> None:
        """Offboard attitude (degrees) + normalised thrust; PX4 applies no angle boost."""
        if self._system is None:
            raise LinkLost("not connected")
        if self._hover is None:
            raise CommandRejected("no newton-to-throttle map: call set_hover_throttle() first")
        from mavsdk.plugins.offboard.offboard import Attitude

        h, tn = self._hover
        thr = min(max(h * cmd.thrust_n / tn, 0.0), 1.0)
        roll, pitch, yaw = quat_to_euler(np.asarray(cmd.q_ned_frd, dtype=float))
        try:
            self.offboard.set_attitude(Attitude(math.degrees(roll), math.degrees(pitch),
                                                math.degrees(yaw), thr))
        except Exception as exc:  # OffboardError
            raise CommandRejected(f"offboard set_attitude: {exc}") from None
        self._targets_sent += 1
        self._last_target_s = self.clock.now()

    # --- time, status, health -----------------------------------------------------------------

    def to_ground_time(self, t_vehicle_s: float) -> float:
        return self._sync.to_ground(t_vehicle_s)

    @property
    def status(self) -> VehicleStatus | None:
        return self._status

    def health(self) -> LinkHealth:
        now = self.clock.now()
        with self._lock:
            c = dict(self._counters, watchdog_offboard_stops=self._watchdog_stops,
                     timesync_stale=self._sync.stale_replies)
            if self._sdk is not None:
                c["foreign_system"] = max(c["foreign_system"], self._sdk.system_count() - 1)
            invalid = (c["nonfinite"] + c["out_of_order"] + c["callback_errors"]
                       + c["foreign_system"])
            hb_age = math.inf if self._last_hb_s is None else now - self._last_hb_s
            return LinkHealth(
                t_s=now, connected=self._connected, heartbeat_age_s=hb_age,
                rates_hz=self._meter.rates(now), rtt_s=self._sync.rtt_s,
                clock_offset_s=self._sync.offset if self._sync.synced else None,
                messages_received=self._received, invalid_messages=invalid, bad_bytes=0,
                reboots_detected=self._sync.reboots, targets_sent=self._targets_sent, counters=c,
                requested_hz=dict(self._requested))
