"""What the ArduPilot-like and PX4-like emulators share: the update loop, MAVLink services
(HEARTBEAT, TIMESYNC, PING, COMMAND_LONG/INT with COMMAND_ACK, message intervals, REQUEST_MESSAGE,
AUTOPILOT_VERSION, the parameter protocol, REQUEST_DATA_STREAM, an empty mission, MAVFTP reads
of the personality's virtual files: ftp.py) and the link to
the flight core. ``update()`` is called by the runner after every physics tick; it does all of the
emulator's I/O (non-blocking), so it runs the same in real time and in lockstep.

Vehicle time (``time_boot_s``) is the world's simulated time plus the boot offset; ``reboot()``
restarts it from zero (telemetry time goes backwards, rates are lost, as on a real reboot). The
clock the vehicle reports (message time stamps, TIMESYNC answers: ``clock_s``) adds the time the
real-time runner gave up when the machine could not keep up (``clock_slip_s``), so that it keeps to
the wall clock like a real autopilot's through a stall of the simulation (runner.py).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from typing import Any

import numpy as np

from drivers.mavlink.codec import mav, text_of
from drivers.sim.autopilot import ftp, telemetry
from drivers.sim.autopilot.endpoint import Endpoint
from drivers.sim.autopilot.flight import Demand, FlightCore
from drivers.sim.autopilot.params import ParamTable, SetOutcome
from drivers.transport import ByteTransport
from groundstation.config import Config
from groundstation.config.sim import LinkFaultConfig, LinkFaultKind
from groundstation.core.frames import quat_to_euler

log = logging.getLogger(__name__)

#: what a GPS loss silences (sim.link_faults kind "position")
POSITION_MESSAGES = frozenset({mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED, mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT})


def true_thrust_curve(world: Any) -> tuple[float, float]:
    """(thrust_max_n, hover_throttle) of the world's true vehicle (WORLD_API.md "Changes")."""
    return float(world.thrust_max_n), float(world.hover_throttle)


class EmulatorBase:
    """Subclasses set the identity constants and implement the personality hooks below."""

    AUTOPILOT = mav.MAV_AUTOPILOT_GENERIC
    SIGNING_AHEAD = 0
    """added to SETUP_SIGNING's initial_timestamp (10 µs units) for our first signed message"""
    SIGNING_SETUP_DISARMED_ONLY = False
    FLIGHT_SW_VERSION = 0
    CAPABILITIES = 0
    PARAM_FLOAT_ENCODING = True
    NAME = "emulator"

    def __init__(self, world: Any, cfg: Config, transport: ByteTransport):
        self.world = world
        self.cfg = cfg
        self.apc = cfg.sim.autopilot
        self.ep = Endpoint(transport, self.apc.system_id, self.apc.component_id)
        self.thrust_max_n, self.true_hover_throttle = true_thrust_curve(world)
        hover = self.apc.hover_throttle_param or self.true_hover_throttle
        self.params: ParamTable = self._make_params(hover)
        self.flight = FlightCore(world, self.thrust_max_n, self.apc.spool_up_s, self.apc.gps,
                                 input_tc_s=self.apc.input_tc_s)
        self._boot_origin_s = float(world.t_s) - self.apc.boot_time_s
        self._next_hb_s = 0.0
        self._next_ctrl_s = 0.0
        self._last_ctrl_s: float | None = None
        self._ctrl_dt = 1.0 / self.apc.control_rate_hz
        self.reboots = 0
        self.texts: list[tuple[float, int, str]] = []
        """every STATUSTEXT sent: (vehicle time, severity, text)"""
        self._prearm_next_s = 0.0
        self._param_queue: list[int] = []
        self._text_id = 0
        self.realtime_clock: Callable[[], float] | None = None
        self.clock_slip_s = 0.0
        """set by the real-time runner: the simulated time its slips gave up, in total"""
        self._slip_at_boot_s = 0.0
        self.link_faults: list[LinkFaultConfig] = list(cfg.sim.link_faults)
        self.ftp = ftp.FtpServer(self._ftp_file)
        """set by the runner in real time: simulated time now, between ticks (TIMESYNC answers)"""

    # --- identity and time --------------------------------------------------------------------

    @property
    def time_boot_s(self) -> float:
        return float(self.world.t_s) - self._boot_origin_s

    @property
    def clock_s(self) -> float:
        """The vehicle's clock as it reports it: ``time_boot_s`` plus the runner's slips since boot
        (the emulator's own schedules stay on ``time_boot_s``: no physics ran in a slip)."""
        return self._reported(self.time_boot_s + (self.clock_slip_s - self._slip_at_boot_s))

    def _reported(self, t_clock_s: float) -> float:
        """A clock reading (boot time plus the slips) as the vehicle reports it: its time since
        boot at ``sim.autopilot.clock_rate``, the slips as they are."""
        rate = self.apc.clock_rate
        if rate == 1.0:
            return t_clock_s
        slips = self.clock_slip_s - self._slip_at_boot_s
        return rate * (t_clock_s - slips) + slips

    @property
    def estimator_ready(self) -> bool:
        return self.time_boot_s >= self.apc.estimator_ready_s

    @property
    def armed(self) -> bool:
        return self.flight.s.armed

    @property
    def throttle_out(self) -> float:
        return self.flight.s.throttle_out

    @property
    def q_target(self) -> np.ndarray:
        return self.flight.s.q_cmd

    def height_m(self) -> float:
        return -float(self.world.position().p_ned[2])

    def yaw_rad(self) -> float:
        return quat_to_euler(self.world.attitude().q_ned_frd)[2]

    def landed_state(self) -> int:
        if self.flight.s.landed or not self.armed:
            return mav.MAV_LANDED_STATE_ON_GROUND
        return mav.MAV_LANDED_STATE_IN_AIR

    def pilot_event(self, ev: Any) -> None:
        """Act on a pilot action now (an RC switch), like a scripted world.pop_pilot_events() one.
        Call it with the runner's lock held when the runner is stepping in real time."""
        self._pilot_event(ev, self.time_boot_s)

    def reboot(self) -> None:
        """A vehicle reboot: time since boot restarts at 0, streams and arming are lost."""
        self.flight.disarm()
        self._boot_origin_s = float(self.world.t_s)
        self._slip_at_boot_s = self.clock_slip_s
        self.ep.clear_streams()
        self._next_hb_s = self._next_ctrl_s = 0.0
        self._last_ctrl_s = None
        self._prearm_next_s = 0.0
        self.reboots += 1
        self.ftp = ftp.FtpServer(self._ftp_file)
        self._on_reboot()

    # --- the loop ---------------------------------------------------------------------------

    def inject_link_fault(self, kind: LinkFaultKind, duration_s: float) -> float:
        """A link fault from now (added at run time, like a scripted one); returns its start in
        world time."""
        t = float(self.world.t_s)
        self.link_faults.append(LinkFaultConfig(kind=kind, t_s=t, duration_s=float(duration_s)))
        return t

    def link_fault(self) -> LinkFaultKind | None:
        """The link fault (``sim.link_faults`` or injected) at the world's time now, if any."""
        t = float(self.world.t_s)
        for f in self.link_faults:
            if f.t_s <= t < f.t_s + f.duration_s:
                return f.kind
        return None

    def update(self) -> None:
        t = self.time_boot_s
        fault = self.link_fault()
        self.ep.muted = fault is LinkFaultKind.SILENT
        if self.ep.muted:
            # out of range: what the ground sends is lost, nothing goes out (the endpoint drops
            # it); the vehicle flies on by itself (its GUID_TIMEOUT, its own failsafes)
            for _ in self.ep.receive():
                pass
            for ev in self.world.pop_pilot_events():
                self._pilot_event(ev, t)
            self._control_due(t)
            self._periodic(t)
            return
        for m in self.ep.receive():
            try:
                self._handle(m, t)
            except (ValueError, TypeError, OverflowError, AttributeError) as exc:
                # a message with absurd fields: count it, never stop the simulation
                self.ep.counters["nonfinite"] += 1
                log.debug("emulator dropped %s: %r", m.get_type(), exc)
        for ev in self.world.pop_pilot_events():
            self._pilot_event(ev, t)
        self._control_due(t)
        self._periodic(t)
        if t + 1e-9 >= self._next_hb_s:
            self._next_hb_s = max(self._next_hb_s + 1.0, t + 0.5)
            if fault is not LinkFaultKind.HEARTBEAT:
                self.send_heartbeat()
        due = self.ep.due(t)  # consumed in a telemetry fault too: the streams restart on schedule
        if fault is LinkFaultKind.POSITION:
            due = [m for m in due if m not in POSITION_MESSAGES]
        if fault is not LinkFaultKind.TELEMETRY:
            for mid in due:
                if self.withheld(mid):
                    continue
                builder = telemetry.BUILDERS.get(mid)
                msg = builder(self) if builder is not None else None
                if msg is not None:
                    self.ep.send(msg)
        self._send_params()

    def _control_due(self, t: float) -> None:
        if t + 1e-9 >= self._next_ctrl_s:
            dt = self._ctrl_dt if self._last_ctrl_s is None else max(t - self._last_ctrl_s, 1e-4)
            self._last_ctrl_s = t
            self._next_ctrl_s = max(self._next_ctrl_s + self._ctrl_dt, t + 0.5 * self._ctrl_dt)
            self._control(t, dt)

    def _control(self, t: float, dt: float) -> None:
        demand = self._demand(t)
        new_hover = self.flight.step(
            t, dt, demand, hover_param=self.hover_param(), boost=self.boost_enabled(),
            speed_up_mps=self.speed_up_mps(), speed_dn_mps=self.speed_dn_mps(),
            land_speed_mps=self.land_speed_mps(), land_alt_low_m=self.land_alt_low_m(),
            learn_hover=self.learns_hover())
        if new_hover is not None:
            self._store_hover(new_hover)
        while self.flight.events:
            self._flight_event(self.flight.events.pop(0), t)

    # --- sending ------------------------------------------------------------------------------

    def send_heartbeat(self) -> None:
        base, custom, status = self._heartbeat_fields()
        self.ep.send(self.ep.mav.heartbeat_encode(mav.MAV_TYPE_QUADROTOR, self.AUTOPILOT, base,
                                                  custom, status, 3))

    def statustext(self, severity: int, text: str) -> None:
        self.texts.append((self.time_boot_s, severity, text))
        log.info("%s: %s", self.NAME, text)
        data = text.encode()[:250]
        if len(data) <= 50:
            self.ep.send(self.ep.mav.statustext_encode(severity, data))
            return
        # MAVLink 2: longer texts go out in 50-byte chunks sharing a non-zero id (as ArduPilot)
        self._text_id = self._text_id % 65535 + 1
        for seq, i in enumerate(range(0, len(data), 50)):
            chunk = data[i:i + 50]
            self.ep.send(self.ep.mav.statustext_encode(severity, chunk, self._text_id, seq))

    def ack(self, command: int, result: int, msg: Any) -> None:
        self.ep.send(self.ep.mav.command_ack_encode(command, result, 0, 0, msg.get_srcSystem(),
                                                    msg.get_srcComponent()))

    def send_param(self, index: int, param_index_field: int | None = None) -> None:
        p = self.params.at(index)
        if p is None:
            return
        self.ep.send(self.ep.mav.param_value_encode(
            p.name.encode(), self.params.wire_value(p), int(p.type), len(self.params),
            index if param_index_field is None else param_index_field))

    def _send_params(self) -> None:
        for _ in range(min(len(self._param_queue), 20)):  # at most 20 per tick (like a paced send)
            self.send_param(self._param_queue.pop(0))

    def send_autopilot_version(self) -> None:
        uid = 0x4D41564C494E4B00 + self.apc.system_id
        self.ep.send(self.ep.mav.autopilot_version_encode(
            self.CAPABILITIES, self.FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8,
            0x1209, 0x5740, uid))

    # --- receiving ----------------------------------------------------------------------------

    def _handle(self, m: Any, t: float) -> None:
        kind = m.get_type()
        if kind == "HEARTBEAT":
            if m.type == mav.MAV_TYPE_GCS:
                self.ep.gcs_sysids.add(m.get_srcSystem())
                self._gcs_heartbeat(m, t)
        elif kind == "TIMESYNC":
            if m.tc1 == 0:
                rt = self.realtime_clock
                # the runner's clock between ticks has the slips in it already
                t_now = t + self.clock_slip_s if rt is None else rt() - self._boot_origin_s
                t_now = self._reported(t_now - self._slip_at_boot_s)
                self._timesync_reply(max(1, int(t_now * 1e9)), int(m.ts1))
        elif kind == "PING":
            if m.target_system == 0:
                self.ep.send(self.ep.mav.ping_encode(m.time_usec, m.seq, m.get_srcSystem(),
                                                     m.get_srcComponent()))
        elif kind in ("COMMAND_LONG", "COMMAND_INT"):
            self._command(m, t)
        elif kind == "PARAM_REQUEST_READ":
            name = text_of(m.param_id)
            if m.param_index != -1:  # ArduPilot and PX4: a given index wins over the name
                self.send_param(m.param_index)
            elif name in self.params:
                self.send_param(self.params.index(name))
        elif kind == "PARAM_REQUEST_LIST":
            self._param_queue = list(range(len(self.params)))
        elif kind == "PARAM_SET":
            self._param_set(m)
        elif kind == "SET_MODE":
            self._set_mode(m.base_mode, m.custom_mode, t, None)
        elif kind == "SET_ATTITUDE_TARGET":
            self._attitude_target(m, t)
        elif kind == "REQUEST_DATA_STREAM":
            self._request_data_stream(m, t)
        elif kind == "SETUP_SIGNING":
            self._setup_signing(m)
        elif kind == "FILE_TRANSFER_PROTOCOL":
            for out in self.ftp.handle(bytes(m.payload)):
                self.ep.send(self.ep.mav.file_transfer_protocol_encode(
                    0, m.get_srcSystem(), m.get_srcComponent(), list(out)))
        elif kind == "MISSION_REQUEST_LIST":
            self.ep.send(self.ep.mav.mission_count_encode(m.get_srcSystem(), m.get_srcComponent(),
                                                          0, getattr(m, "mission_type", 0)))

    def provision_signing(self, key: bytes, timestamp: int) -> None:
        """A vehicle that already holds ``key`` (as after a SETUP_SIGNING before this boot)."""
        self.ep.enable_signing(key, timestamp)

    def _setup_signing(self, m: Any) -> None:
        """SETUP_SIGNING: a key enables (or, arriving signed with the current key, replaces)
        signing at once, from the given timestamp plus ``SIGNING_AHEAD``; an all-zero key with
        timestamp 0 disables it; refused while armed when ``SIGNING_SETUP_DISARMED_ONLY``. Once
        signing is on, an unsigned SETUP_SIGNING never gets here (the codec refuses it;
        ArduPilot accepts unsigned messages on its channel 0, USB: this emulator is stricter)."""
        if m.target_system not in (0, self.ep.system_id):
            return
        if self.armed and self.SIGNING_SETUP_DISARMED_ONLY:
            self.statustext(mav.MAV_SEVERITY_WARNING, "ERROR: Won't setup signing when armed")
            return
        key = bytes(int(b) & 0xFF for b in m.secret_key)
        if not any(key) and int(m.initial_timestamp) == 0:
            self.ep.disable_signing()
            log.info("%s: signing disabled", self.NAME)
            return
        self.ep.enable_signing(key, int(m.initial_timestamp) + self.SIGNING_AHEAD)
        log.info("%s: signing enabled", self.NAME)  # never the key

    def _command(self, m: Any, t: float) -> None:
        cmd = int(m.command)
        result: int | None
        p = [m.param1, m.param2, m.param3, m.param4]
        if m.get_type() == "COMMAND_INT":
            p += [m.x * 1e-7, m.y * 1e-7, m.z]
        else:
            p += [m.param5, m.param6, m.param7]
        if cmd == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
            result = self._set_message_interval(p, t)
        elif cmd == mav.MAV_CMD_GET_MESSAGE_INTERVAL:
            mid = int(p[0]) if math.isfinite(p[0]) else -1
            iv = self.ep.interval_of(mid)
            self.ep.send(self.ep.mav.message_interval_encode(
                max(mid, 0) & 0xFFFF, int(iv * 1e6) if iv > 0 else -1))
            result = mav.MAV_RESULT_ACCEPTED
        elif cmd == mav.MAV_CMD_REQUEST_MESSAGE:
            result = self._request_message(p[0])
        elif cmd == mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self.send_autopilot_version()
            result = mav.MAV_RESULT_ACCEPTED
        elif cmd == mav.MAV_CMD_COMPONENT_ARM_DISARM:
            result = self._arm_disarm(p, t)
        elif cmd == mav.MAV_CMD_DO_SET_MODE:
            result = self._set_mode(p[0], p[1], t, p[2])
        else:
            result = self._personality_command(cmd, p, t, m)
        if result is None:
            return
        if result == mav.MAV_RESULT_UNSUPPORTED:
            self.ep.counters["unsupported_commands"] += 1
        self.ack(cmd, result, m)

    def _request_message(self, param1: float) -> int:
        if not math.isfinite(param1):
            return mav.MAV_RESULT_DENIED
        mid = int(param1)
        if mid == mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            self.send_autopilot_version()
            return mav.MAV_RESULT_ACCEPTED
        if mid == mav.MAVLINK_MSG_ID_HEARTBEAT:
            self.send_heartbeat()
            return mav.MAV_RESULT_ACCEPTED
        builder = telemetry.BUILDERS.get(mid)
        if builder is None:
            return mav.MAV_RESULT_FAILED
        msg = builder(self)
        if msg is None:
            return mav.MAV_RESULT_FAILED
        self.ep.send(msg)
        return mav.MAV_RESULT_ACCEPTED

    def _param_set(self, m: Any) -> None:
        name = text_of(m.param_id)
        value = self.params.from_wire(name, float(m.param_value), int(m.param_type))
        outcome = self.params.set(name, value)
        if outcome is SetOutcome.IGNORED:
            self.ep.counters["param_set_ignored"] = self.ep.counters.get("param_set_ignored", 0) + 1
            return
        if outcome is SetOutcome.DENIED:
            self._param_denied(name)
        self._param_changed(name)
        self.send_param(self.params.index(name), self._param_set_reply_index(name))

    def _request_data_stream(self, m: Any, t: float) -> None:
        groups = {
            mav.MAV_DATA_STREAM_RAW_SENSORS: [mav.MAVLINK_MSG_ID_RAW_IMU],
            mav.MAV_DATA_STREAM_EXTENDED_STATUS: [mav.MAVLINK_MSG_ID_SYS_STATUS],
            mav.MAV_DATA_STREAM_POSITION: [mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
                                           mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED],
            mav.MAV_DATA_STREAM_EXTRA1: [mav.MAVLINK_MSG_ID_ATTITUDE],
            mav.MAV_DATA_STREAM_EXTRA2: [mav.MAVLINK_MSG_ID_VFR_HUD],
            mav.MAV_DATA_STREAM_EXTRA3: [mav.MAVLINK_MSG_ID_BATTERY_STATUS,
                                         mav.MAVLINK_MSG_ID_SYSTEM_TIME],
        }
        if m.req_stream_id == mav.MAV_DATA_STREAM_ALL:
            ids = [i for g in groups.values() for i in g]
        else:
            ids = groups.get(m.req_stream_id, [])
        rate = float(m.req_message_rate) if m.start_stop else 0.0
        for mid in ids:
            self.ep.set_interval(mid, 1.0 / rate if rate > 0 else 0.0, t)

    def health(self) -> dict[str, int]:
        return dict(self.ep.health(), reboots=self.reboots)

    # --- personality hooks --------------------------------------------------------------------

    def _make_params(self, hover: float) -> ParamTable:
        raise NotImplementedError

    def _heartbeat_fields(self) -> tuple[int, int, int]:
        raise NotImplementedError

    def _demand(self, t: float) -> Demand:
        raise NotImplementedError

    def _set_message_interval(self, p: list[float], t: float) -> int:
        raise NotImplementedError

    def _arm_disarm(self, p: list[float], t: float) -> int:
        raise NotImplementedError

    def _set_mode(self, base_mode: float, custom: float, t: float, sub: float | None) -> int:
        raise NotImplementedError

    def _attitude_target(self, m: Any, t: float) -> None:
        raise NotImplementedError

    def _personality_command(self, cmd: int, p: list[float], t: float, m: Any) -> int | None:
        return mav.MAV_RESULT_UNSUPPORTED

    def _pilot_event(self, ev: Any, t: float) -> None:
        pass

    def _flight_event(self, name: str, t: float) -> None:
        pass

    def withheld(self, msg_id: int) -> bool:
        """A stream the personality does not send now (PX4: its estimator's, before alignment)."""
        return False

    def _timesync_reply(self, tc1_ns: int, ts1: int) -> None:
        self.ep.send(self.ep.mav.timesync_encode(tc1_ns, ts1))

    def _periodic(self, t: float) -> None:
        pass

    def _gcs_heartbeat(self, m: Any, t: float) -> None:
        self.ep.gcs_heartbeat_s = t

    def _on_reboot(self) -> None:
        pass

    def _ftp_file(self, path: str) -> bytes | None:
        """A virtual file served over MAVFTP (None: no such file)."""
        return None

    def _param_denied(self, name: str) -> None:
        pass

    def _param_changed(self, name: str) -> None:
        pass

    def _param_set_reply_index(self, name: str) -> int | None:
        return None

    def hover_param(self) -> float:
        raise NotImplementedError

    def _store_hover(self, value: float) -> None:
        pass

    def learns_hover(self) -> bool:
        return False

    def boost_enabled(self) -> bool:
        return False

    def speed_up_mps(self) -> float:
        return self.apc.wpnav_speed_up_cms * 0.01

    def speed_dn_mps(self) -> float:
        return self.apc.wpnav_speed_dn_cms * 0.01

    def land_speed_mps(self) -> float:
        return self.apc.land_speed_cms * 0.01

    def land_alt_low_m(self) -> float:
        return self.apc.land_alt_low_m
