"""ArduPilot Copter over pymavlink (groundstation.ports.VehicleLink), per shared/MAVLINK.md.

    link = ArduPilotLink("udpin:0.0.0.0:14550", MonotonicClock(), cfg.link)          # real time
    link = ArduPilotLink(pipe_end, runner.clock(), cfg.link, threaded=False)          # lockstep
    ident = link.connect(); link.request_rates(cfg.link.rates_hz())
    setup = link.params.prepare_attitude_control()
    link.set_hover_throttle(setup.hover_throttle_param, m * g)
    link.commands.set_mode(FlightMode.GUIDED_NOGPS); link.commands.arm()
    timing = link.send_attitude_target(cmd)
    for m in link.take_messages(): recorder.mavlink(m.outgoing, m.t_s, m.raw)   # the .tlog

Composed like MAVSDK's plugins, each part owning its state: the :class:`MavlinkSession` (transport,
reader, clock sync, raw-message buffer), :class:`ArduPilotCommands` (``link.commands``: the
COMMAND_ACK table, the mode and arming expectations) and :class:`ArduPilotParams` (``link.params``:
the PARAM_VALUE cache, ATC_ANGLE_BOOST). The parts are made with the session by :meth:`connect` and
register the messages they handle with it; the link itself keeps the HEARTBEAT status, the stream
rates and the attitude-target path. A :class:`~drivers.mavlink.forward.Forwarder` (``forward=``,
made by the CLI from ``link.forward``) puts second ground stations on the link; its pilot switch
holds our targets after their mode change.

Thrust: targets carry newtons; the driver sends ``throttle = hover_throttle * thrust_n /
hover_thrust_n`` as GUID_OPTIONS-bit-3 normalised thrust. ArduPilot multiplies that thrust by
``1 / cos(tilt)`` of its CURRENT attitude when ATC_ANGLE_BOOST = 1 (AC_AttitudeControl_Multi::
get_throttle_boosted, applied by ModeGuided::angle_control_run through set_throttle_out(.., true,
..)). ``params.prepare_attitude_control`` sets ATC_ANGLE_BOOST = 0 (LinkConfig.disable_angle_boost)
so the thrust sent is the collective thrust; whenever the driver knows or must assume the boost is
on (its default is 1, and any PARAM_VALUE seen updates it), it divides the boost out, multiplying
by cos(tilt) of the latest measured attitude (or of the commanded one when that is stale).
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Mapping
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from drivers.mavlink.codec import MAVLinkMessage, mav, msg_id
from drivers.mavlink.commands import ArduPilotCommands
from drivers.mavlink.forward import Forwarder
from drivers.mavlink.modes import copter_mode, px4_mode
from drivers.mavlink.params import ArduPilotParams
from drivers.mavlink.session import IMU_NAMES, RAW_CAPACITY, MavlinkSession
from drivers.mavlink.signing import SigningError, load_key, wall_timestamp
from drivers.pending import PendingChange
from drivers.transport import ByteTransport, open_transport
from groundstation.config.link import LinkConfig
from groundstation.core.control import ControlLimits
from groundstation.core.frames import quat_to_rot
from groundstation.core.gate import (
    GateResult,
    gate_command,
    gate_throttle,
    safe_hold,
    widest_limits,
    yaw_rad_of,
)
from groundstation.core.types import AttitudeCommand, FlightMode, VehicleStatus
from groundstation.ports import (
    AutopilotKind,
    Clock,
    CommandRejected,
    LinkEvent,
    LinkEventKind,
    LinkHealth,
    LinkLost,
    LinkSample,
    RawMessage,
    SendTiming,
    VehicleIdentity,
    VehicleLink,
)

log = logging.getLogger(__name__)


def _version_text(v: int) -> str:
    kinds = {0: "-dev", 64: "-alpha", 128: "-beta", 192: "-rc", 255: ""}
    return f"{(v >> 24) & 0xFF}.{(v >> 16) & 0xFF}.{(v >> 8) & 0xFF}{kinds.get(v & 0xFF, '')}"


class ArduPilotLink:
    """See the module docstring. ``source`` is a connection string or a ready transport;
    ``raw_capacity`` bounds the messages kept for :meth:`take_messages`; ``forward``: second
    ground stations on this link (:mod:`drivers.mavlink.forward`), opened by :meth:`connect`."""

    def __init__(self, source: str | ByteTransport, clock: Clock, cfg: LinkConfig | None = None, *,
                 threaded: bool = True, raw_capacity: int = RAW_CAPACITY,
                 forward: Forwarder | None = None):
        self.cfg = cfg or LinkConfig()
        self.clock = clock
        self._source = source
        self._threaded = threaded
        self._raw_capacity = raw_capacity
        self._s: MavlinkSession | None = None
        self._commands: ArduPilotCommands | None = None
        self._params: ArduPilotParams | None = None
        self._identity: VehicleIdentity | None = None
        self._status: VehicleStatus | None = None
        self._pending_mode = PendingChange[FlightMode]()
        self._pending_arm = PendingChange[bool]()
        self._requested: dict[str, float] = {}
        self._imu_name = "HIGHRES_IMU"
        self._imu_requested_s: float | None = None
        self._low_rates: set[str] = set()
        self._next_rate_check_s = 0.0
        self._hover: tuple[float, float] | None = None
        self._limits: ControlLimits | None = None
        self._targets_sent = 0
        self._last_target_s: float | None = None
        self._forward = forward
        self._held_for_pilot = 0
        """attitude targets not sent: a forwarded GCS (the pilot) switched the mode"""
        self._firmware = ""

    # --- the parts ----------------------------------------------------------------------------

    @property
    def session(self) -> MavlinkSession:
        if self._s is None:
            raise LinkLost("not connected: call connect() first")
        return self._s

    @property
    def commands(self) -> ArduPilotCommands:
        if self._commands is None:
            raise LinkLost("not connected: call connect() first")
        return self._commands

    @property
    def params(self) -> ArduPilotParams:
        if self._params is None:
            raise LinkLost("not connected: call connect() first")
        return self._params

    # --- connection ---------------------------------------------------------------------------

    def connect(self, timeout_s: float | None = None) -> VehicleIdentity:
        timeout = self.cfg.connect_timeout_s if timeout_s is None else timeout_s
        if self._s is None:
            src = self._source
            try:
                transport = open_transport(src, self.cfg.baud) if isinstance(src, str) else src
            except OSError as exc:  # refused, no such device, address in use
                raise LinkLost(f"cannot open {src}: {exc}") from exc
            fw = self._forward
            if fw is not None:
                try:
                    fw.open()
                except OSError as exc:
                    if isinstance(src, str):
                        transport.close()
                    raise LinkLost(str(exc)) from exc
            s = MavlinkSession(transport, self.clock, self.cfg, threaded=self._threaded,
                               on_reboot=self._on_reboot, raw_capacity=self._raw_capacity)
            s.register("HEARTBEAT", self._on_heartbeat)
            s.register("AUTOPILOT_VERSION", self._on_version)
            self._commands = ArduPilotCommands(s, self.clock, self.cfg, status=lambda: self._status,
                                               pending_mode=self._pending_mode,
                                               pending_arm=self._pending_arm,
                                               pilot=None if fw is None else fw.pilot_switch)
            self._params = ArduPilotParams(s, self.clock, self.cfg)
            self._s = s
            key = self._key()
            if key is not None and not self.cfg.signing_setup:
                s.enable_signing(key)  # the vehicle already has the key: sign from the first byte
            s.start()
            if fw is not None:
                fw.attach(s.send, commanding=self._commanding, now=self.clock.now,
                          threaded=self._threaded, after_mode=lambda: s.command_long(
                              mav.MAV_CMD_REQUEST_MESSAGE, [mav.MAVLINK_MSG_ID_HEARTBEAT]))
                s.forward = fw
                fw.start()
        s = self._s
        s.send_heartbeat()
        found = s.wait_until(lambda: s.first_heartbeat is not None, timeout)
        hb = s.first_heartbeat
        if not found or hb is None:
            url = s.transport.url
            refused = s.codec.unsigned_refused + s.codec.bad_signature
            if isinstance(self._source, str):  # ours to close; connect() may be called again
                self.close()
                self._s = self._commands = self._params = None
            why = (f" ({refused} messages refused for a missing or wrong signature: is the "
                   f"vehicle's key the one in link.signing_key_file? link.signing_setup = true "
                   f"sends it)") if refused else ""
            raise LinkLost(f"no autopilot HEARTBEAT within {timeout:.1f} s on {url}{why}")
        if self.cfg.signing_setup and self.cfg.signing_key_file and not s.codec.signing:
            self.setup_signing(timeout_s=timeout)
        s.begin_sync()
        s.command_long(mav.MAV_CMD_REQUEST_MESSAGE, [mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION])
        self.params.request("ATC_ANGLE_BOOST")
        s.wait_until(lambda: bool(self._firmware), min(1.0, timeout))
        autopilot = {mav.MAV_AUTOPILOT_ARDUPILOTMEGA: AutopilotKind.ARDUPILOT,
                     mav.MAV_AUTOPILOT_PX4: AutopilotKind.PX4}.get(hb.autopilot,
                                                                   AutopilotKind.OTHER)
        self._identity = VehicleIdentity(s.target_system or 0, s.target_component, autopilot,
                                         int(hb.type), self._firmware)
        log.info("connected: %s", self._identity)
        return self._identity

    # --- signing ------------------------------------------------------------------------------

    def _key(self) -> bytes | None:
        return load_key(self.cfg.signing_key_file) if self.cfg.signing_key_file else None

    def setup_signing(self, key: bytes | None = None, timeout_s: float = 5.0) -> None:
        """Give the vehicle our signing key (SETUP_SIGNING, sent unsigned: the vehicle has no key
        yet, so use a link you trust), then sign everything and refuse what is not signed.
        ``SigningError`` when no correctly signed message comes back within ``timeout_s``."""
        s = self.session
        key = key if key is not None else self._key()
        if key is None:
            raise SigningError("no signing key: set link.signing_key_file")
        if self._status is not None and self._status.armed:
            raise SigningError("the vehicle is armed: ArduPilot ignores SETUP_SIGNING while "
                               "armed (\"Won't setup signing when armed\"); disarm first")
        with s.lock:
            previous = s.codec.signing_key
            raw = s.codec.encode("setup_signing", s.target_system or 0, s.target_component,
                                 list(key), wall_timestamp())
            s.send(raw, keep=False)  # the key must not reach the .tlog
            s.enable_signing(key)
            before = s.codec.signed_accepted
            refused = s.codec.unsigned_refused + s.codec.bad_signature
        if not s.wait_until(lambda: s.codec.signed_accepted > before, timeout_s):
            with s.lock:  # back to the key (or none) the vehicle still has: the link stays usable
                refused = s.codec.unsigned_refused + s.codec.bad_signature - refused
                if previous is None:
                    s.codec.disable_signing()
                else:
                    s.enable_signing(previous)
            raise SigningError(f"SETUP_SIGNING sent, but no message signed with the new key came "
                               f"back within {timeout_s:.1f} s ({refused} refused); the link "
                               f"keeps its previous signing state")
        log.info("MAVLink signing on: the vehicle signs with our key")

    def close(self) -> None:
        if self._s is not None:
            self._s.stop()
            self._s.transport.close()
        if self._forward is not None:
            self._forward.close()

    def _commanding(self) -> bool:
        """We sent an attitude target less than ``forward_guard_s`` ago (a forward's set-points
        are refused meanwhile)."""
        t = self._last_target_s
        return t is not None and self.clock.now() - t <= self.cfg.forward_guard_s

    @property
    def identity(self) -> VehicleIdentity | None:
        return self._identity

    def take_messages(self) -> list[RawMessage]:
        """Every whole MAVLink message written or read since the last call, as sent and as
        received (before any filtering), stamped when written or read: outgoing in wire order,
        incoming in read order, the two interleaved as they were kept. At most ``raw_capacity``;
        older ones are dropped and counted in ``health().counters["raw_dropped"]``."""
        return [] if self._s is None else self._s.take_messages()

    # --- telemetry ----------------------------------------------------------------------------

    def poll(self) -> list[LinkSample]:
        s = self.session
        out = s.drain()
        now = self.clock.now()
        with s.lock:
            self._check_streams(now)
        return out + s.drain()

    def request_rates(self, rates_hz: Mapping[str, float]) -> dict[str, bool]:
        s = self.session
        out: dict[str, bool] = {}
        for name, hz in rates_hz.items():
            try:
                mid = msg_id(name)
            except (KeyError, AttributeError):
                out[name] = False
                continue
            ok = self._set_interval(mid, hz)
            out[name] = ok
            if ok:
                self._requested[name] = self._effective_hz(hz)
                if name in IMU_NAMES:
                    self._imu_name = name
                    self._imu_requested_s = self.clock.now()
        with s.lock:
            self._low_rates.clear()
            self._next_rate_check_s = self.clock.now() + self.cfg.rate_window_s + 0.5
        return out

    @staticmethod
    def _effective_hz(hz: float) -> float:
        """The rate ArduPilot will produce: it stores the interval in whole milliseconds."""
        if hz <= 0:
            return 0.0
        ms = max(1, int(1e6 / hz) // 1000)
        return 1000.0 / ms

    def _set_interval(self, mid: int, hz: float) -> bool:
        interval_us = -1 if hz <= 0 else int(1e6 / hz)
        res = self.commands.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, [mid, interval_us, 0],
                                    self.cfg.command_timeout_s * (self.cfg.command_retries + 1))
        return res == mav.MAV_RESULT_ACCEPTED

    def _check_streams(self, now: float) -> None:
        """IMU fallback (HIGHRES_IMU → SCALED_IMU → RAW_IMU) and low-rate events."""
        s = self.session
        t_req = self._imu_requested_s
        if t_req is not None and now - t_req > self.cfg.imu_fallback_s:
            heard = any(s.meter.counts.get(n, 0) for n in IMU_NAMES)
            if not heard and self._imu_name != "RAW_IMU" and s.connected:
                hz = self._requested.pop(self._imu_name, self.cfg.imu_rate_hz)
                nxt = IMU_NAMES[IMU_NAMES.index(self._imu_name) + 1]
                self._imu_name = nxt
                self._imu_requested_s = now
                s.command_long(mav.MAV_CMD_SET_MESSAGE_INTERVAL, [msg_id(nxt), int(1e6 / hz), 0])
                self._requested[nxt] = self._effective_hz(hz)
                s.samples.append(LinkEvent(now, LinkEventKind.IMU_FALLBACK,
                                           f"no IMU message: requested {nxt}"))
            elif heard:
                self._imu_requested_s = None
        if now >= self._next_rate_check_s and self._requested and s.connected:
            self._next_rate_check_s = now + 1.0
            rates = s.meter.rates(now)
            for name, want in self._requested.items():
                got = rates.get(name, 0.0)
                low = want > 0 and got < (1.0 - self.cfg.rate_tolerance) * want
                if low and name not in self._low_rates:
                    self._low_rates.add(name)
                    s.samples.append(LinkEvent(now, LinkEventKind.RATE_LOW,
                                               f"{name} at {got:.1f} Hz, requested {want:.1f} Hz"))
                elif not low:
                    self._low_rates.discard(name)

    def _on_reboot(self, t: float) -> None:
        """Rates live in the autopilot's RAM: ask again (fire and forget, from the reader)."""
        s = self.session
        for name, hz in self._requested.items():
            s.command_long(mav.MAV_CMD_SET_MESSAGE_INTERVAL, [msg_id(name), int(1e6 / hz), 0])

    # --- message handlers (reader context, session lock held) ---------------------------------

    def _on_heartbeat(self, m: MAVLinkMessage, t: float) -> None:
        s = self.session
        if m.autopilot == mav.MAV_AUTOPILOT_PX4:
            mode = px4_mode(m.custom_mode)
        else:
            mode = copter_mode(m.custom_mode)
        armed = bool(m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
        st = VehicleStatus(t, mode, armed, int(m.custom_mode), int(m.system_status))
        prev = self._status
        self._status = st
        s.samples.append(st)
        if self._forward is not None and self._forward.pilot_switch.seen(mode, t):
            log.warning("the forwarded GCS's mode change did not take: attitude targets again")
        if prev is None:
            return
        if prev.custom_mode != st.custom_mode:
            commanded = self._pending_mode.claim(mode, t)
            s.samples.append(LinkEvent(t, LinkEventKind.MODE_CHANGED,
                                       f"{prev.mode.value} -> {mode.value}", mode, prev.mode,
                                       commanded))
        if prev.armed != st.armed:
            commanded = self._pending_arm.claim(armed, t)
            s.samples.append(LinkEvent(t, LinkEventKind.ARMED if armed else LinkEventKind.DISARMED,
                                       "", mode, None, commanded))

    def _on_version(self, m: MAVLinkMessage, t: float) -> None:
        self._firmware = _version_text(int(m.flight_sw_version))

    # --- targets ------------------------------------------------------------------------------

    def set_hover_throttle(self, hover_throttle: float, hover_thrust_n: float) -> None:
        if not (0.0 < hover_throttle < 1.0 and hover_thrust_n > 0.0):
            raise ValueError(f"bad hover map: throttle {hover_throttle}, thrust {hover_thrust_n} N")
        self._hover = (float(hover_throttle), float(hover_thrust_n))

    def set_output_limits(self, limits: ControlLimits) -> None:
        self._limits = limits

    def throttle_for(self, cmd: AttitudeCommand) -> float:
        """The normalised thrust sent for ``cmd`` (newtons through the hover map, boost undone),
        after the output gate."""
        return self._gated(cmd)[1]

    def _throttle(self, q_ned_frd: NDArray[np.float64], thrust_n: float) -> float:
        """Newtons through the hover map, the angle boost undone (not clipped)."""
        if self._hover is None:
            raise CommandRejected("no newton-to-throttle map: call set_hover_throttle() first")
        h, tn = self._hover
        thr = h * thrust_n / tn
        if self.params.angle_boost:
            att = self.session.latest_attitude
            fresh = att is not None and self.clock.now() - att.t_recv_s <= self.cfg.attitude_fresh_s
            q = att.q_ned_frd if fresh and att is not None else q_ned_frd
            c = float(quat_to_rot(q)[2, 2])
            inverted = min(max(10.0 * c, 0.0), 1.0)
            thr = thr * min(max(c, 0.1), 1.0) / inverted if inverted > 0 else 0.0
        return thr

    def _gated(self, cmd: AttitudeCommand) -> tuple[GateResult, float]:
        """The output gate (``core.gate``), the last step before encoding: the target and the
        throttle to send; a violation gives the safe hold (level at the measured heading)."""
        if self._hover is None:
            raise CommandRejected("no newton-to-throttle map: call set_hover_throttle() first")
        h, tn = self._hover
        limits = self._limits or widest_limits(tn)
        att = self.session.latest_attitude
        heading = None if att is None else yaw_rad_of(att.q_ned_frd)
        g = gate_command(cmd, limits, tn, heading)
        thr, bad = gate_throttle(self._throttle(g.q_ned_frd, g.thrust_n), h)
        if bad:
            hold = safe_hold(limits, tn, heading)
            g = GateResult(hold.q_ned_frd, hold.thrust_n, g.violations + bad)
            thr, _ = gate_throttle(self._throttle(hold.q_ned_frd, hold.thrust_n), h)
        return g, thr

    def send_attitude_target(self, cmd: AttitudeCommand) -> SendTiming:
        """SET_ATTITUDE_TARGET (quaternion + thrust, rates ignored), through the output gate.
        ``encode_s`` covers the gate, the thrust map and packing, ``write_s`` the transport write."""
        t0 = time.perf_counter()
        s = self.session
        if self._forward is not None and self._forward.pilot_switch.holds_targets:
            self._held_for_pilot += 1  # the pilot's switch wins, before its HEARTBEAT shows it
            return SendTiming(time.perf_counter() - t0, 0.0, ())
        g, thr = self._gated(cmd)
        if g.violations:
            with s.lock:
                s.counters["gate_violations"] += 1
            log.warning("output gate: %s in %r: safe hold sent", ",".join(g.violations), cmd)
        q = g.q_ned_frd
        t_boot_ms = int(max(0.0, s.sync.to_vehicle(self.clock.now())) * 1000.0) & 0xFFFFFFFF
        raw = s.codec.encode("set_attitude_target", t_boot_ms, s.target_system or 0,
                             s.target_component, 0b00000111,
                             [float(q[0]), float(q[1]), float(q[2]), float(q[3])],
                             0.0, 0.0, 0.0, thr)
        encode_s = time.perf_counter() - t0
        write_s = s.send(raw)
        self._targets_sent += 1
        self._last_target_s = self.clock.now()
        return SendTiming(encode_s, write_s, g.violations)

    # --- time, status, health -----------------------------------------------------------------

    def to_ground_time(self, t_vehicle_s: float) -> float:
        return self.session.sync.to_ground(t_vehicle_s)

    @property
    def status(self) -> VehicleStatus | None:
        return self._status

    def health(self) -> LinkHealth:
        now = self.clock.now()
        if self._s is None:
            return LinkHealth(t_s=now, connected=False, heartbeat_age_s=math.inf)
        s = self._s
        with s.lock:
            c = dict(s.counters, **s.vehicle.counts, bad_frames=s.codec.bad_frames,
                     unknown_messages=s.codec.unknown,
                     future_clamped=s.sync.future_clamped, timesync_stale=s.sync.stale_replies,
                     false_clock_jumps=s.sync.false_jumps, clock_steps=s.sync.clock_steps,
                     raw_dropped=s.raw_dropped, unsigned_refused=s.codec.unsigned_refused,
                     bad_signature=s.codec.bad_signature, signed_accepted=s.codec.signed_accepted)
            if s.kernel_dropped is not None:
                c["kernel_dropped"] = s.kernel_dropped
            if self._forward is not None:
                c.update(self._forward.counters(), targets_held_for_pilot=self._held_for_pilot)
            invalid = (c["foreign_system"] + c["nonfinite"] + c["implausible"]
                       + c["out_of_order"] + c["handler_errors"] + c["spoofed_source"])
            hb_age = math.inf if s.last_hb_s is None else now - s.last_hb_s
            msg_age = math.inf if s.last_valid_s is None else now - s.last_valid_s
            return LinkHealth(
                t_s=now, connected=s.connected, heartbeat_age_s=hb_age, message_age_s=msg_age,
                rates_hz=s.meter.rates(now), rtt_s=s.sync.rtt_s,
                clock_offset_s=s.sync.offset if s.sync.synced else None,
                messages_received=s.messages_received, invalid_messages=invalid,
                bad_bytes=s.codec.bad_bytes, reboots_detected=s.sync.reboots,
                targets_sent=self._targets_sent, counters=c, requested_hz=dict(self._requested),
                signing=s.signing_state, other_autopilots=tuple(s.other_autopilots.values()),
                spoofed=c["spoofed_source"], packets_seen=s.seq.received,
                packets_lost=s.seq.lost)


if TYPE_CHECKING:
    _conforms: type[VehicleLink] = ArduPilotLink  # mypy proves the structural match
