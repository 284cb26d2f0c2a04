"""PX4 over MAVSDK 4.x, the native binding (groundstation.ports.VehicleLink).

    link = Px4Link("udpin:0.0.0.0:14540", MonotonicClock(), cfg.link)   # or "udpin://0.0.0.0:14540"
    link.connect(); link.request_rates(cfg.link.rates_hz())
    setup = link.params.prepare_attitude_control()
    link.set_hover_throttle(setup.hover_throttle_param, m * g)
    link.send_attitude_target(cmd)   # before set_mode(OFFBOARD): PX4 needs the stream first
    link.commands.set_mode(FlightMode.OFFBOARD)

Composed like MAVSDK's plugins, each part owning its state: :class:`Px4Telemetry` (subscriptions,
samples, status, clock sync, liveness; made with the link), and, made by :meth:`connect` on the
MAVSDK system, :class:`Px4Offboard` (setpoints and the offboard watchdog), :class:`Px4Commands`
(``link.commands``), :class:`Px4Params` (``link.params``) and :class:`Px4Direct` (our own MAVLink
messages). The mode and arming expectations the commands set and the telemetry claims are small
``PendingChange`` objects given to both.

MAVSDK brings its own MAVLink stack and threads; this driver adds one housekeeping thread (10 Hz):
TIMESYNC exchanges (through the mavlink_direct plugin; the offset maps the telemetry's
``timestamp_us`` to ground time), link-loss detection, and the offboard watchdog (see
:mod:`drivers.px4.offboard`: it stops offboard when the application stops sending, and the
HEARTBEAT then reports a MODE_CHANGED event with ``commanded`` False). Real time only (MAVSDK runs
on the wall clock); lockstep runs use ArduPilot.

Raw messages (the flight log's flight.tlog): MAVSDK hands out no bytes; it forwards what the
vehicle sends (and its own HEARTBEAT, not its commands or setpoints) to a local socket the driver
reads (:mod:`drivers.px4.tap`), and
:meth:`Px4Link.take_messages` returns them (the oldest dropped beyond 20000, counted in
``raw_dropped``).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

from drivers.pending import PendingChange
from drivers.px4 import convert
from drivers.px4.commands import Px4Commands
from drivers.px4.direct import Px4Direct
from drivers.px4.offboard import Px4Offboard
from drivers.px4.params import Px4Params
from drivers.px4.tap import Px4Tap
from drivers.px4.telemetry import Px4Telemetry
from groundstation.config.link import LinkConfig
from groundstation.core.control import ControlLimits
from groundstation.core.frames import quat_to_euler
from groundstation.core.gate import GateResult, gate_command, gate_throttle, safe_hold, widest_limits
from groundstation.core.types import AttitudeCommand, FlightMode, VehicleStatus
from groundstation.ports import (
    AutopilotKind,
    Clock,
    CommandRejected,
    LinkHealth,
    LinkLost,
    LinkSample,
    RawMessage,
    SendTiming,
    VehicleIdentity,
    VehicleLink,
)

if TYPE_CHECKING:
    from mavsdk import Mavsdk, System
    from mavsdk.plugins.telemetry.telemetry import Telemetry

log = logging.getLogger(__name__)

#: our stream names → the MAVSDK rate setter (and the MAVLink message it requests)
RATE_SETTERS = {
    "ATTITUDE_QUATERNION": "set_rate_attitude_quaternion",
    "ATTITUDE": "set_rate_attitude_quaternion",
    "HIGHRES_IMU": "set_rate_imu", "SCALED_IMU": "set_rate_scaled_imu",
    "RAW_IMU": "set_rate_raw_imu",
    "LOCAL_POSITION_NED": "set_rate_position_velocity_ned",
    "GLOBAL_POSITION_INT": "set_rate_velocity_ned", "BATTERY_STATUS": "set_rate_battery",
    "SYS_STATUS": "set_rate_battery", "EXTENDED_SYS_STATE": "set_rate_landed_state",
}
#: our stream names → the name the rate meter counts (one per MAVSDK subscription). The attitude
#: arrives as ATTITUDE_QUATERNION and is counted as "ATTITUDE", the stream the application asks
#: for and the pre-flight report reads (counted under the message's name, it read 0.0 Hz there)
METER_NAME = {"ATTITUDE_QUATERNION": "ATTITUDE", "SYS_STATUS": "BATTERY_STATUS"}


class Px4Link:
    """See the module docstring."""

    def __init__(self, url: str, clock: Clock, cfg: LinkConfig | None = None):
        self.cfg = cfg or LinkConfig()
        self.clock = clock
        self.url = convert.mavsdk_url(url, self.cfg.baud)
        self._pending_mode = PendingChange[FlightMode]()
        self._pending_arm = PendingChange[bool]()
        self._offboard: Px4Offboard | None = None
        self._tel = Px4Telemetry(clock, self.cfg, pending_mode=self._pending_mode,
                                 pending_arm=self._pending_arm,
                                 on_mode_change=self._on_mode_change)
        self._commands: Px4Commands | None = None
        self._params: Px4Params | None = None
        self._direct: Px4Direct | None = None
        self._identity: VehicleIdentity | None = None
        self._hover: tuple[float, float] | None = None
        self._limits: ControlLimits | None = None
        self._requested: dict[str, float] = {}
        self._targets_sent = 0
        self._sdk: Mavsdk | None = None
        self._system: System | None = None
        self._rate_setters: Telemetry | None = None
        """MAVSDK's telemetry plugin (its ``set_rate_*``)"""
        self._thread: threading.Thread | None = None
        self._running = False
        self._tap: Px4Tap | None = None

    # --- the parts ----------------------------------------------------------------------------

    @property
    def commands(self) -> Px4Commands:
        if self._commands is None:
            raise LinkLost("not connected: call connect() first")
        return self._commands

    @property
    def params(self) -> Px4Params:
        if self._params is None:
            raise LinkLost("not connected: call connect() first")
        return self._params

    def _on_mode_change(self, mode: FlightMode) -> None:
        if self._offboard is not None:
            self._offboard.on_mode_change(mode)

    # --- connection ---------------------------------------------------------------------------

    def connect(self, timeout_s: float | None = None) -> VehicleIdentity:
        from mavsdk import ComponentType, Configuration, Mavsdk
        from mavsdk.enums import ForwardingOption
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
        result = self._sdk.add_any_connection_with_forwarding(self.url, ForwardingOption.ON)
        if int(result) != 0:  # ConnectionResult.SUCCESS
            self._sdk.destroy()
            self._sdk = None
            raise LinkLost(f"MAVSDK cannot open {self.url}: {result!r}")
        self._tap = Px4Tap(self.clock, self.cfg.system_id, on_timesync=self._tel.on_raw_timesync)
        result = self._sdk.add_any_connection_with_forwarding(self._tap.url, ForwardingOption.ON)
        if int(result) != 0:
            log.warning("no flight.tlog: MAVSDK cannot open %s: %r", self._tap.url, result)
            self._tap.close()
            self._tap = None
        system = self._sdk.first_autopilot(timeout)
        if system is None:
            self._sdk.destroy()
            self._sdk = None
            raise LinkLost(f"no PX4 autopilot within {timeout:.1f} s on {self.url}")
        self._system = system
        system_id = int(system.get_system_id())
        telemetry, direct = Telemetry(system), MavlinkDirect(system)
        self._rate_setters = telemetry
        self._offboard = Px4Offboard(Offboard(system), self.clock, self.cfg)
        self._direct = Px4Direct(direct, self.cfg, system_id)
        self._commands = Px4Commands(Action(system), self.clock, self.cfg, telemetry=self._tel,
                                     offboard=self._offboard,
                                     command_long=self._direct.command_long,
                                     pending_mode=self._pending_mode,
                                     pending_arm=self._pending_arm,
                                     prime_offboard=self._prime_offboard)
        self._params = Px4Params(Param(system), self.cfg, ensure_alive=self._tel.ensure_alive)
        self._tel.subscribe(telemetry, direct, system_id, timesync_from_direct=self._tap is None)
        ap = system.autopilot_type()
        autopilot = {1: AutopilotKind.PX4, 2: AutopilotKind.ARDUPILOT}.get(int(ap),
                                                                         AutopilotKind.OTHER)
        self._identity = VehicleIdentity(system_id, 1, autopilot, 2, self._firmware(system))
        self._running = True
        self._thread = threading.Thread(target=self._housekeeping, name="px4-link", daemon=True)
        self._thread.start()
        deadline = self.clock.now() + min(2.0, timeout)
        while self._tel.status is None and self.clock.now() < deadline:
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
        if self._tap is not None:
            self._tap.close()

    @property
    def identity(self) -> VehicleIdentity | None:
        return self._identity

    def take_messages(self) -> list[RawMessage]:
        """Both directions since the last call, from MAVSDK's forwarding (module docstring)."""
        return [] if self._tap is None else self._tap.take()

    def _need(self) -> None:
        if self._system is None:
            raise LinkLost("not connected: call connect() first")
        self._tel.ensure_alive()

    # --- housekeeping thread ------------------------------------------------------------------

    def _housekeeping(self) -> None:
        while self._running:
            try:
                self._tick(self.clock.now())
            except Exception:  # keep the watchdog alive whatever happens
                log.exception("px4 housekeeping")
            self.clock.sleep(0.05)

    def _tick(self, now: float) -> None:
        ts1 = self._tel.timesync_due(now)
        if ts1 is not None and self._direct is not None:
            self._direct.send("TIMESYNC", {"tc1": 0, "ts1": ts1})
        self._tel.check_link(now)
        if self._offboard is not None:
            self._offboard.watchdog(now)

    # --- telemetry ----------------------------------------------------------------------------

    def poll(self) -> list[LinkSample]:
        return self._tel.drain()

    def request_rates(self, rates_hz: Mapping[str, float]) -> dict[str, bool]:
        self._need()
        out = {}
        for name, hz in rates_hz.items():
            setter = RATE_SETTERS.get(name)
            if setter is None:
                out[name] = False
                continue
            try:
                getattr(self._rate_setters, setter)(float(hz))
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

    def set_output_limits(self, limits: ControlLimits) -> None:
        self._limits = limits

    def send_attitude_target(self, cmd: AttitudeCommand) -> SendTiming:
        """Offboard attitude (degrees) + normalised thrust; PX4 applies no angle boost. The output
        gate (``core.gate``) is the last step before the conversion: a violation sends the safe
        hold (level at the measured heading, hover thrust). ``encode_s`` covers the gate, the
        thrust map and the conversion to angles, ``write_s`` the call handing the setpoint to
        MAVSDK (which sends it from its own thread)."""
        t0 = time.perf_counter()
        if self._system is None or self._offboard is None:
            raise LinkLost("not connected")
        if self._hover is None:
            raise CommandRejected("no newton-to-throttle map: call set_hover_throttle() first")
        h, tn = self._hover
        limits = self._limits or widest_limits(tn)
        heading = self._tel.heading_rad
        g = gate_command(cmd, limits, tn, heading)
        thr, bad = gate_throttle(h * g.thrust_n / tn, h)
        if bad:
            hold = safe_hold(limits, tn, heading)
            g = GateResult(hold.q_ned_frd, hold.thrust_n, g.violations + bad)
            thr, _ = gate_throttle(h * hold.thrust_n / tn, h)
        if g.violations:
            with self._tel.lock:
                self._tel.counters["gate_violations"] += 1
            log.warning("output gate: %s in %r: safe hold sent", ",".join(g.violations), cmd)
        roll, pitch, yaw = quat_to_euler(g.q_ned_frd)
        roll_deg, pitch_deg, yaw_deg = math.degrees(roll), math.degrees(pitch), math.degrees(yaw)
        encode_s = time.perf_counter() - t0
        write_s = self._offboard.set_attitude(roll_deg, pitch_deg, yaw_deg, thr)
        self._targets_sent += 1
        return SendTiming(encode_s, write_s, g.violations)

    def _prime_offboard(self) -> None:
        """The safe hold (level at the measured heading, hover thrust) as the first setpoint."""
        if self._hover is None:
            raise CommandRejected("no newton-to-throttle map: call set_hover_throttle() first")
        tn = self._hover[1]
        hold = safe_hold(self._limits or widest_limits(tn), tn, self._tel.heading_rad)
        self.send_attitude_target(AttitudeCommand(self.clock.now(), hold.q_ned_frd, hold.thrust_n))

    # --- time, status, health -----------------------------------------------------------------

    def to_ground_time(self, t_vehicle_s: float) -> float:
        return self._tel.sync.to_ground(t_vehicle_s)

    @property
    def status(self) -> VehicleStatus | None:
        return self._tel.status

    def health(self) -> LinkHealth:
        now = self.clock.now()
        tel = self._tel
        with tel.lock:
            c = dict(tel.counters, timesync_stale=tel.sync.stale_replies,
                     raw_dropped=0 if self._tap is None else self._tap.dropped,
                     watchdog_offboard_stops=0 if self._offboard is None
                     else self._offboard.watchdog_stops)
            if self._direct is not None:
                c["callback_errors"] += self._direct.send_errors
            if self._sdk is not None:
                c["foreign_system"] = max(c["foreign_system"], self._sdk.system_count() - 1)
            invalid = (c["nonfinite"] + c["implausible"] + c["out_of_order"] + c["callback_errors"]
                       + c["foreign_system"])
            hb_age = math.inf if tel.last_hb_s is None else now - tel.last_hb_s
            msg_age = math.inf if tel.last_valid_s is None else now - tel.last_valid_s
            return LinkHealth(
                t_s=now, connected=tel.connected, heartbeat_age_s=hb_age, message_age_s=msg_age,
                rates_hz=tel.meter.rates(now), rtt_s=tel.sync.rtt_s,
                clock_offset_s=tel.sync.offset if tel.sync.synced else None,
                messages_received=tel.received, invalid_messages=invalid, bad_bytes=0,
                reboots_detected=tel.sync.reboots, targets_sent=self._targets_sent, counters=c,
                requested_hz=dict(self._requested))


if TYPE_CHECKING:
    _conforms: type[VehicleLink] = Px4Link  # mypy proves the structural match
