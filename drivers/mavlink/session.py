"""The plumbing of a MAVLink ground-station link: transport, codec, the one reader, our HEARTBEAT,
TIMESYNC, liveness, rate metering, time stamping, the sample queue and the raw-message buffer.

Two ways to run, same code:

- ``threaded=True`` (real time): :meth:`start` launches exactly one reader thread. It waits on the
  transport, decodes, handles, and also sends our 1 Hz HEARTBEAT and the TIMESYNC requests.
- ``threaded=False`` (lockstep): no thread; :meth:`service` does the same work and is called from
  ``poll()`` and from every wait of a command, which advances simulated time through the injected
  clock's ``sleep`` between services.

Nothing escapes :meth:`service`: malformed bytes are counted by the codec, messages from another
system id and non-finite or out-of-order samples are counted and dropped.

Who the vehicle is (the lock on one autopilot, by ids and, on UDP, by address) is
:class:`drivers.mavlink.vehicle_lock.VehicleLock`; the session shows it every message. With signing on
(:meth:`MavlinkSession.enable_signing`) the codec refuses everything not signed with the key, so a
spoofer on the vehicle's own address is refused too.

The parts of a driver (its commands, its parameters, the link itself) :meth:`register` a handler for
the message types they own (COMMAND_ACK, PARAM_VALUE, ...): one handler per type, called from the
reader with the session lock held. Every whole message written or read is kept, bounded, for the
flight log (:meth:`take_messages`). With second ground stations (:attr:`MavlinkSession.forward`,
:mod:`drivers.mavlink.forward`) each message of the vehicle goes to them as received.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any

import numpy as np

from drivers.clocksync import ClockSync
from drivers.handover import take_all
from drivers.mavlink import decode
from drivers.mavlink.codec import MavCodec, MAVLinkMessage, mav
from drivers.mavlink.dedupe import DuplicateFilter
from drivers.mavlink.forward import Forwarder
from drivers.mavlink.seqloss import SeqLoss
from drivers.mavlink.signing import wall_timestamp
from drivers.mavlink.vehicle_lock import Address, VehicleLock
from drivers.rates import RateMeter
from drivers.transport import ByteTransport, DatagramTransport
from groundstation.config.link import LinkConfig
from groundstation.core.plausibility import (
    PositionTrack,
    SensorBounds,
    check_sample,
    implausible_time,
)
from groundstation.core.types import AttitudeSample, StatusText
from groundstation.ports import (
    Clock,
    LinkEvent,
    LinkEventKind,
    LinkLost,
    LinkSample,
    RawMessage,
    SigningState,
)

log = logging.getLogger(__name__)

IMU_NAMES = ("HIGHRES_IMU", "SCALED_IMU", "RAW_IMU")
SERVICE_BATCH = 64
"""datagrams one :meth:`MavlinkSession.service` reads at most (the rest waits in the socket)"""
RAW_CAPACITY = 10000
"""raw messages kept for :meth:`MavlinkSession.take_messages` (about 20 s of a busy link)"""

Handler = Callable[[MAVLinkMessage, float], None]
"""``handler(msg, t_recv_s)``, called by the reader with the session lock held"""

class MavlinkSession:
    def __init__(self, transport: ByteTransport, clock: Clock, cfg: LinkConfig, *, threaded: bool,
                 on_reboot: Callable[[float], None] | None = None,
                 raw_capacity: int = RAW_CAPACITY):
        self.transport = transport
        self._datagrams: DatagramTransport | None = (
            transport if isinstance(transport, DatagramTransport) else None)
        """the transport when it knows datagrams (UDP); checked once: an isinstance against a
        runtime Protocol costs tens of microseconds, per service() call it was"""
        self.clock = clock
        self.cfg = cfg
        self.threaded = threaded
        self.codec = MavCodec(cfg.system_id, cfg.component_id)
        self.lock = threading.RLock()
        self.changed = threading.Condition(self.lock)
        """notified after every batch of received messages (threaded waits)"""
        self.sync = ClockSync(cfg.timesync_window, cfg.reboot_backjump_s)
        self.meter = RateMeter(cfg.rate_window_s)
        self.samples: deque[LinkSample] = deque(maxlen=100000)
        self.counters: dict[str, int] = {
            "nonfinite": 0, "unknown_enum": 0, "out_of_order": 0, "handler_errors": 0,
            "statustext": 0, "dropped_samples": 0, "gate_violations": 0, "implausible": 0,
            "duplicates": 0,
        }
        """what the session refused or noted; the vehicle lock counts its own (``vehicle.counts``)"""
        self.vehicle = VehicleLock(cfg, self.samples.append)
        self._dups = DuplicateFilter(cfg.duplicate_window_s)
        self.seq = SeqLoss()
        """frames of the locked vehicle missing in its sequence numbers (the link's packet loss)"""
        self.last_rx_s: float | None = None
        """ground time of the last message from the vehicle (any, before its checks)"""
        self.last_valid_s: float | None = None
        """... of the last one that passed every check (the link's liveness)"""
        self.last_hb_s: float | None = None
        self.connected = False
        self.messages_received = 0
        self.datagrams_read = 0
        """datagrams read from a datagram transport (UDP), whatever they held"""
        self.kernel_dropped: int | None = None
        """datagrams the kernel dropped for our socket, its buffer full (UDP on Linux; read
        about once a second): lost before we could count them any other way"""
        self._next_drops_s = 0.0
        self.latest_attitude: AttitudeSample | None = None
        self.bounds = SensorBounds()
        """physical bounds: samples beyond them are dropped and counted ("implausible")"""
        self._positions = PositionTrack()
        self.recent_texts: deque[StatusText] = deque(maxlen=64)
        self._raw: deque[RawMessage] = deque(maxlen=max(1, raw_capacity))
        self._raw_lock = threading.Lock()
        self.raw_dropped = 0
        """raw messages pushed out of the full buffer before anyone took them"""
        self._tx_lock = threading.Lock()
        self._next_hb_s = -1.0
        self._next_ts_s = -1.0
        self._ts_burst = 0
        self._text_chunks: dict[int, list[bytes]] = {}
        self._thread: threading.Thread | None = None
        self._running = False
        self._handlers: dict[str, Handler] = {}
        self._on_reboot = on_reboot
        self.forward: Forwarder | None = None
        """second ground stations: each vehicle message goes to them (:meth:`_dispatch`); in
        lockstep their messages are delivered by :meth:`service`"""

    # the locked vehicle, as the driver's parts ask for it
    @property
    def target_system(self) -> int | None:
        return self.vehicle.target_system

    @property
    def target_component(self) -> int:
        return self.vehicle.target_component

    @property
    def vehicle_address(self) -> Address | None:
        return self.vehicle.address

    @property
    def first_heartbeat(self) -> MAVLinkMessage | None:
        return self.vehicle.first_heartbeat

    @property
    def other_autopilots(self) -> dict[tuple[int, int], str]:
        return self.vehicle.other_autopilots

    def register(self, kind: str, handler: Handler) -> None:
        """Route the messages of type ``kind`` (``"COMMAND_ACK"``) to ``handler``; one per type."""
        if kind in self._handlers:
            raise ValueError(f"{kind} already has a handler")
        self._handlers[kind] = handler

    # --- lifecycle ----------------------------------------------------------------------------

    def start(self) -> None:
        if self.threaded and self._thread is None:
            self._running = True
            self._thread = threading.Thread(target=self._reader, name="mavlink-reader", daemon=True)
            self._thread.start()

    def stop(self) -> None:
        self._running = False
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None

    def _reader(self) -> None:
        while self._running:
            try:
                self.transport.wait(0.02)
                self.service()
            except Exception:  # the reader must survive anything; bugs are logged, not fatal
                self.counters["handler_errors"] += 1
                log.exception("MAVLink reader error")

    def ensure_alive(self) -> None:
        """``LinkLost`` once the autopilot, heard before, stopped answering."""
        if not self.connected and self.first_heartbeat is not None:
            raise LinkLost("the autopilot is not answering (link lost)")

    # --- raw messages (the flight log) --------------------------------------------------------

    def _keep(self, outgoing: bool, t: float, raw: bytes) -> None:
        """Buffer one message for the flight log (outgoing: under the write lock, so in wire
        order)."""
        with self._raw_lock:
            if len(self._raw) == self._raw.maxlen:
                self.raw_dropped += 1
            self._raw.append(RawMessage(outgoing, t, raw))

    def take_messages(self) -> list[RawMessage]:
        """Every message written or read since the last call, in the order kept (each direction
        in order)."""
        with self._raw_lock:
            out = list(self._raw)
            self._raw.clear()
        return out

    # --- sending ------------------------------------------------------------------------------

    def send(self, raw: bytes, *, keep: bool = True) -> float:
        """Write one whole message; returns how long the write took (perf-counter seconds).
        ``keep=False`` leaves it out of the flight log (SETUP_SIGNING carries the key)."""
        with self._tx_lock:
            t0 = time.perf_counter()
            self.transport.write(raw)
            write_s = time.perf_counter() - t0
            if keep:
                self._keep(True, self.clock.now(), raw)
        return write_s

    def encode_send(self, name: str, *args: Any) -> None:
        self.send(self.codec.encode(name, *args))

    def send_heartbeat(self) -> None:
        self.encode_send("heartbeat", mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0,
                         mav.MAV_STATE_ACTIVE)

    def send_timesync(self, now: float) -> None:
        self.encode_send("timesync", 0, self.sync.request(now))

    def command_long(self, cmd: int, params: list[float], confirmation: int = 0) -> None:
        p = (list(params) + [0.0] * 7)[:7]
        self.encode_send("command_long", self.target_system or 0, self.target_component, cmd,
                         confirmation, *p)

    # --- receiving ----------------------------------------------------------------------------

    def service(self) -> None:
        """Read what arrived (at most :data:`SERVICE_BATCH` datagrams), handle it, then the
        periodic duties (heartbeat, TIMESYNC, liveness).

        The session lock is taken per datagram, not for the whole batch: under a flood (10^5
        mutated frames) a batch costs tens of milliseconds, and the flight loop's ``poll()`` and
        ``health()`` would wait for all of it (bench_faults.py, "100000 mutated frames"). What is
        not read now stays in the socket for the next call."""
        batches: list[tuple[Address | None, list[MAVLinkMessage]]]
        if self._datagrams is not None:
            grams = self._datagrams.read_datagrams(SERVICE_BATCH)
            self.datagrams_read += len(grams)
            now = self.clock.now()
            batches = [(addr, self.codec.decode_datagram(d)) for addr, d in grams]
        else:
            data = self.transport.read()
            now = self.clock.now()
            batches = [(None, self.codec.decode(data))] if data else []
        for addr, msgs in batches:
            if msgs:
                with self.lock:
                    for m in msgs:
                        self._dispatch(m, now, addr)
        if self.forward is not None and not self.threaded:
            self.forward.pump()
        with self.lock:
            if batches:
                self.changed.notify_all()
            self._periodic(now)

    def _dispatch(self, m: MAVLinkMessage, t: float, addr: Address | None = None) -> None:
        raw = bytes(m.get_msgbuf())
        self._keep(False, t, raw)
        if not self.vehicle.admit(m, addr, t):
            return
        src, comp, kind = m.get_srcSystem(), m.get_srcComponent(), m.get_type()
        if self._dups.is_duplicate((src, comp, m.get_seq(), m.get_msgId(), m.get_crc()), t):
            self.counters["duplicates"] += 1
            return
        if self.forward is not None:
            self.forward.from_vehicle(raw)
        self.seq.see(src, comp, m.get_seq())
        self.messages_received += 1
        self.last_rx_s = t
        if not self.connected:
            self.connected = True
            if self.messages_received > 1:
                self.samples.append(LinkEvent(t, LinkEventKind.LINK_RESTORED))
        conv = decode.CONVERTERS.get(kind)
        tv = decode.vehicle_time_s(m) if conv is not None else None
        if tv is None:
            self.meter.tick(kind, t)  # stamped telemetry ticks at its measurement time instead
        refused = self._refused()
        try:
            if kind == "HEARTBEAT":
                self.last_hb_s = t
            elif kind == "TIMESYNC":
                self._timesync(m, t)
            elif kind == "STATUSTEXT":
                self._statustext(m, t)
            if conv is not None:
                self._telemetry(kind, conv, m, t, tv)
            handler = self._handlers.get(kind)
            if handler is not None:
                handler(m, t)
        except (ValueError, TypeError, OverflowError, KeyError, IndexError) as exc:
            self.counters["handler_errors"] += 1
            log.debug("dropped %s: %r", kind, exc)
        if self._refused() == refused:
            self.last_valid_s = t

    def _refused(self) -> int:
        """Messages from the vehicle refused after decoding (the liveness counts none of them)."""
        c, sync = self.counters, self.sync
        return (c["nonfinite"] + c["unknown_enum"] + c["implausible"] + c["out_of_order"]
                + c["handler_errors"] + sync.stale_replies + sync.false_jumps)

    # --- signing ------------------------------------------------------------------------------

    def enable_signing(self, key: bytes) -> None:
        """Sign every message from now on and refuse any not signed with ``key``."""
        self.codec.enable_signing(key, wall_timestamp())

    @property
    def signing_state(self) -> SigningState:
        if not self.codec.signing:
            return SigningState.OFF
        return SigningState.ON if self.codec.signed_accepted > 0 else SigningState.WAITING

    def _timesync(self, m: MAVLinkMessage, t: float) -> None:
        if m.tc1 == 0:  # the vehicle asks us: answer with our time
            self.encode_send("timesync", max(1, int(round(t * 1e9))), m.ts1)
            return
        before = self.sync.reboots
        self.sync.on_reply(int(m.tc1), int(m.ts1), t)
        if self.sync.reboots != before:
            self._rebooted(t)

    def _telemetry(self, kind: str, conv: decode.Converter, m: MAVLinkMessage, t: float,
                   tv: float | None) -> None:
        t_meas = t
        if tv is not None:
            if not np.isfinite(tv):
                self.counters["nonfinite"] += 1
                return
            if implausible_time(tv, self.bounds) is not None:
                self.counters["implausible"] += 1
                return
            before = self.sync.reboots
            stamped = self.sync.stamp(kind, tv, t)
            if self.sync.reboots != before:
                self._rebooted(t)
                stamped = self.sync.stamp(kind, tv, t)
            if stamped is None:
                self.counters["out_of_order"] += 1
                return
            t_meas = stamped
            # achieved rate on the vehicle's clock: free of our polling and transport jitter
            self.meter.tick(kind, t_meas)
        try:
            out = conv(m, t_meas, t)
        except decode.UnknownEnum as exc:
            self.counters["unknown_enum"] += 1
            log.debug("dropped %s: %s", kind, exc)
            return
        except decode.Implausible as exc:
            self.counters["implausible"] += 1
            log.debug("dropped %s: %s", kind, exc)
            return
        except ValueError:
            self.counters["nonfinite"] += 1
            return
        for s in out:
            why, self._positions = check_sample(s, self.bounds, self._positions)
            if why is not None:
                self.counters["implausible"] += 1
                log.debug("dropped %s: %s", kind, why)
                continue
            if isinstance(s, AttitudeSample):
                self.latest_attitude = s
            self._push(s)

    def _statustext(self, m: MAVLinkMessage, t: float) -> None:
        raw = bytes(m.text) if isinstance(m.text, bytes | bytearray) else str(m.text).encode(
            "utf-8", "replace")
        raw = raw.split(b"\x00", 1)[0]
        tid = int(getattr(m, "id", 0) or 0)
        if tid:
            parts = self._text_chunks.setdefault(tid, [])
            parts.append(raw)
            if len(raw) >= 50 and len(parts) < 5:
                return  # more chunks follow
            raw = b"".join(self._text_chunks.pop(tid))
        self.counters["statustext"] += 1
        st = StatusText(t, int(m.severity), raw.decode("utf-8", "replace"))
        self.recent_texts.append(st)
        self._push(st)

    def _push(self, s: LinkSample) -> None:
        if len(self.samples) == self.samples.maxlen:
            self.counters["dropped_samples"] += 1
        self.samples.append(s)

    def _rebooted(self, t: float) -> None:
        self.samples.append(LinkEvent(t, LinkEventKind.VEHICLE_REBOOT,
                                      f"vehicle time went backwards (reboot {self.sync.reboots})"))
        self._ts_burst = 5
        self._next_ts_s = t
        if self._on_reboot is not None:
            self._on_reboot(t)

    # --- periodic duties ----------------------------------------------------------------------

    def _periodic(self, now: float) -> None:
        if self._datagrams is not None and now >= self._next_drops_s:
            self._next_drops_s = now + 1.0
            self.kernel_dropped = self._datagrams.kernel_drops()
        if now >= self._next_hb_s:
            self._next_hb_s = max(self._next_hb_s + self.cfg.heartbeat_period_s, now + 0.5
                                  * self.cfg.heartbeat_period_s)
            self.send_heartbeat()
        if self.first_heartbeat is not None and now >= self._next_ts_s:
            period = self.cfg.timesync_period_s
            if self.sync.drifting:
                period = min(period, self.cfg.timesync_drift_period_s)
            if self._ts_burst > 0:  # converge quickly after connecting or a reboot
                self._ts_burst -= 1
                period = min(period, 0.1)
            self._next_ts_s = now + period
            self.send_timesync(now)
        if self.connected and self.last_rx_s is not None \
                and now - self.last_rx_s > self.cfg.link_timeout_s:
            self.connected = False
            quiet = now - self.last_rx_s
            self.samples.append(LinkEvent(now, LinkEventKind.LINK_LOST,
                                          f"nothing from the autopilot for {quiet:.1f} s"))

    def begin_sync(self) -> None:
        self._ts_burst = 5
        self._next_ts_s = -1.0

    # --- waiting (both modes) -----------------------------------------------------------------

    def wait_until(self, pred: Callable[[], bool], timeout_s: float) -> bool:
        """Wait until ``pred()`` (checked under the lock) or ``timeout_s`` of the injected clock.
        Lockstep: services the link and sleeps the clock (advancing the simulation)."""
        deadline = self.clock.now() + timeout_s
        while True:
            if not self.threaded:
                self.service()
            with self.lock:
                if pred():
                    return True
                remaining = deadline - self.clock.now()
                if remaining <= 0:
                    return False
                if self.threaded:
                    self.changed.wait(min(remaining, 0.05))
                    continue
            self.clock.sleep(min(self.cfg.lockstep_poll_s, remaining))

    def drain(self) -> list[LinkSample]:
        if not self.threaded:
            self.service()
        return take_all(self.samples)

    def texts_since(self, t: float) -> list[StatusText]:
        """STATUSTEXT received at or after ground time ``t`` (kept briefly for command reasons)."""
        return [s for s in self.recent_texts if s.t_recv_s >= t]
