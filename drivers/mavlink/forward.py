"""Second ground stations on the vehicle's link (``--forward URL``), as MAVProxy's ``--out``.

    fw = Forwarder(("udpout:127.0.0.1:14551", "tcpin:0.0.0.0:5763"), cfg.link)
    link = ArduPilotLink(url, clock, cfg.link, forward=fw)   # connect() opens and starts it

- **Vehicle → forwards**: every message of the locked vehicle (after the session's checks: ids,
  address, signature, duplicates) goes to each forward as received, its bytes unchanged (a
  signature included). :meth:`Forwarder.from_vehicle` writes it at once, from wherever the session
  read it (its reader thread; the flight loop in lockstep), with the transports' non-blocking
  writes: a full socket buffer, a TCP client gone or nobody listening is counted
  (``forward_write_errors``), never retried or waited for. Our own messages to the vehicle are not
  forwarded, nor are forwards' messages to one another.
- **Forwards → vehicle**: one thread (``mavlink-forward``) reads every forward and parses what
  came with its own parser per forward: bytes that are no MAVLink are counted
  (``forward_bad_bytes``), nothing raises. Each message goes to the vehicle unchanged
  (:func:`classify` decides), except:

  - *set-points* (:data:`SETPOINTS`: SET_ATTITUDE_TARGET, SET_POSITION_TARGET_LOCAL_NED and
    _GLOBAL_INT, SET_ACTUATOR_CONTROL_TARGET) while the ground station commands (it sent an
    attitude target less than ``link.forward_guard_s`` ago): refused, counted
    (``forward_setpoints_refused``). Afterwards (the ground station disengaged, the pilot took
    over) they pass.
  - *stream-rate requests* (REQUEST_DATA_STREAM; COMMAND_LONG/INT SET_MESSAGE_INTERVAL): always
    refused (``forward_rate_requests_refused``). ArduPilot keeps the rates per link, and the link
    is shared: MAVProxy asks for every stream at 4 Hz, which would replace our 15 Hz IMU and
    attitude. A forward sees the streams we requested.
  - *mode changes* (SET_MODE; COMMAND_LONG/INT DO_SET_MODE): always pass, first recorded in the
    :class:`PilotSwitch` as the pilot's. Until we ask for a mode ourselves, the link then sends
    no attitude target (unless the pilot chose GUIDED_NOGPS) and stops resending its own mode
    change, so the pilot wins even before the vehicle's HEARTBEAT shows the new mode (a
    HEARTBEAT more than :data:`PILOT_REFUSED_S` later still in GUIDED_NOGPS means the vehicle
    refused the change: the hold ends, our targets flow again). Right
    after it, the link asks for a HEARTBEAT (REQUEST_MESSAGE): the supervisor sees the new mode
    one round trip later, not up to a heartbeat period (1 s) later, and takes it as the pilot's
    (a mode it did not ask for).

  MANUAL_CONTROL and RC_CHANNELS_OVERRIDE pass: they are a pilot's sticks, which ArduPilot takes as
  RC input (a flight-mode channel among them: the pilot's switch must win) and ignores in
  GUIDED_NOGPS. Parameters, arming, missions, commands pass unchanged.

In threaded links the forward thread sends to the vehicle itself; in lockstep it queues and the
session delivers in :meth:`Forwarder.pump` from its ``service()``, on the loop's thread.
"""

from __future__ import annotations

import enum
import logging
import math
import threading
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from drivers.mavlink.codec import MavCodec, MAVLinkMessage, mav
from drivers.mavlink.modes import copter_mode
from drivers.transport import ByteTransport, open_transport, parse_url
from groundstation.config.link import LinkConfig
from groundstation.core.types import FlightMode

log = logging.getLogger(__name__)

SETPOINTS = frozenset({"SET_ATTITUDE_TARGET", "SET_POSITION_TARGET_LOCAL_NED",
                       "SET_POSITION_TARGET_GLOBAL_INT", "SET_ACTUATOR_CONTROL_TARGET"})
"""messages a forward may not send while the ground station commands"""

PILOT_REFUSED_S = 1.0
"""a HEARTBEAT this long after the pilot's mode change still showing GUIDED_NOGPS: the vehicle
refused it (a bad mode number), and our targets flow again (the one asked for right after the
change comes one round trip later)"""

INBOUND_CAPACITY = 1000
"""lockstep: a forward's messages waiting for the next service(); beyond, dropped and counted"""


class Kind(enum.Enum):
    OTHER = "other"
    SETPOINT = "setpoint"
    RATE_REQUEST = "rate_request"
    MODE_CHANGE = "mode_change"


def classify(m: MAVLinkMessage) -> Kind:
    """What a forward's message is, for :class:`Forwarder`'s rules (the module docstring)."""
    kind = m.get_type()
    if kind in SETPOINTS:
        return Kind.SETPOINT
    if kind == "REQUEST_DATA_STREAM":
        return Kind.RATE_REQUEST
    if kind == "SET_MODE":
        return Kind.MODE_CHANGE
    if kind in ("COMMAND_LONG", "COMMAND_INT"):
        cmd = int(m.command)
        if cmd == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
            return Kind.RATE_REQUEST
        if cmd == mav.MAV_CMD_DO_SET_MODE:
            return Kind.MODE_CHANGE
    return Kind.OTHER


def requested_copter_mode(m: MAVLinkMessage) -> FlightMode:
    """The Copter mode a SET_MODE or DO_SET_MODE asks for (UNKNOWN when it cannot be read)."""
    raw = m.custom_mode if m.get_type() == "SET_MODE" else m.param2
    try:
        value = float(raw)
    except (TypeError, ValueError):
        return FlightMode.UNKNOWN
    return copter_mode(int(value)) if math.isfinite(value) else FlightMode.UNKNOWN


class PilotSwitch:
    """The latest mode change a forwarded ground station sent (the pilot's), shared by the
    forwarder (which records it), the link (which holds its targets) and the commands (which stop
    re-sending our own mode change). Thread-safe: one tuple, replaced whole."""

    def __init__(self) -> None:
        self._latest: tuple[FlightMode, float] | None = None
        self._ours_s = -math.inf

    def pilot(self, mode: FlightMode, t_s: float) -> None:
        """A forward asked for ``mode`` at ground time ``t_s`` (it is being sent to the vehicle)."""
        self._latest = (mode, t_s)

    def ours(self, t_s: float) -> None:
        """We ask for a mode ourselves at ``t_s``: from now on the pilot's earlier switch no longer
        holds our targets."""
        self._ours_s = t_s

    def seen(self, mode: FlightMode, t_s: float) -> bool:
        """The vehicle reports ``mode`` at ``t_s``: when the pilot's change was refused (still
        GUIDED_NOGPS :data:`PILOT_REFUSED_S` after it) the hold ends; True then."""
        p = self._latest
        if self.holds_targets and p is not None and mode is FlightMode.GUIDED_NOGPS \
                and t_s - p[1] > PILOT_REFUSED_S:
            self._ours_s = t_s
            return True
        return False

    def since(self, t_s: float) -> FlightMode | None:
        """The mode the pilot asked for at or after ``t_s``, else None."""
        p = self._latest
        return p[0] if p is not None and p[1] >= t_s else None

    @property
    def holds_targets(self) -> bool:
        """The pilot switched away from GUIDED_NOGPS after our latest own mode request."""
        p = self._latest
        return p is not None and p[1] >= self._ours_s and p[0] is not FlightMode.GUIDED_NOGPS


@dataclass
class _Forward:
    """One forward: its transport, its parser and what it did."""

    url: str
    transport: ByteTransport
    codec: MavCodec = field(default_factory=lambda: MavCodec(0, 0))
    counts: dict[str, int] = field(default_factory=lambda: dict.fromkeys(
        ("out", "write_errors", "in", "passed", "setpoints_refused", "rate_requests_refused",
         "mode_changes", "inbound_dropped"), 0))

    def write_errors_now(self) -> int:
        return int(getattr(self.transport, "write_errors", 0))


class Forwarder:
    """See the module docstring. ``urls`` are checked here (``ValueError`` names the bad one);
    the sockets open in :meth:`open`. ``transports`` (tests) replaces opening by URL."""

    def __init__(self, urls: Sequence[str], cfg: LinkConfig, *,
                 transports: Sequence[ByteTransport] | None = None) -> None:
        for u in urls:
            kind = parse_url(u).kind
            if kind == "memory":
                raise ValueError(f"forward {u!r}: a memory pipe cannot be a forward")
        self.urls = tuple(urls)
        self.cfg = cfg
        self._given = list(transports) if transports is not None else None
        self.forwards: list[_Forward] = []
        self.pilot_switch = PilotSwitch()
        self._send: Callable[[bytes], object] | None = None
        self._commanding: Callable[[], bool] = lambda: False
        self._after_mode: Callable[[], object] = lambda: None
        self._now: Callable[[], float] = lambda: 0.0
        self._threaded = True
        self._inbound: deque[tuple[_Forward, bytes, bool]] = deque()
        """(forward, bytes, a mode change) waiting to go to the vehicle"""
        self._lock = threading.Lock()
        """guards the counters and the inbound queue (forward thread against the session's)"""
        self._thread: threading.Thread | None = None
        self._running = False
        self._closed = False

    # --- lifecycle ----------------------------------------------------------------------------

    def open(self) -> None:
        """Open every forward's transport (``OSError`` naming the URL: port in use, refused)."""
        if self.forwards and not self._closed:
            return
        self._closed = False
        if self._given is not None:
            self.forwards = [_Forward(t.url, t) for t in self._given]
            return
        opened: list[_Forward] = []
        for u in self.urls:
            try:
                opened.append(_Forward(u, open_transport(u, self.cfg.baud)))
            except OSError as exc:
                for f in opened:
                    f.transport.close()
                raise OSError(f"cannot open forward {u}: {exc}") from exc
        self.forwards = opened

    def attach(self, send: Callable[[bytes], object], *, commanding: Callable[[], bool],
               now: Callable[[], float], threaded: bool,
               after_mode: Callable[[], object] = lambda: None) -> None:
        """Where a forward's messages go (``send(raw)``: the session's write), whether the ground
        station commands now, the ground clock, what to do after a mode change went (ask for a
        HEARTBEAT); ``threaded`` False: they wait for :meth:`pump`."""
        self._send, self._commanding, self._now, self._threaded = send, commanding, now, threaded
        self._after_mode = after_mode

    def start(self) -> None:
        self.open()
        if self._thread is None and self.forwards:
            self._running = True
            self._thread = threading.Thread(target=self._reader, name="mavlink-forward",
                                            daemon=True)
            self._thread.start()

    def close(self) -> None:
        self._running = False
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        for f in self.forwards:
            f.transport.close()
        self._closed = True

    # --- vehicle → forwards -------------------------------------------------------------------

    def from_vehicle(self, raw: bytes) -> None:
        """One vehicle message, as received, to every forward (non-blocking writes; a failure is
        counted, the message lost for that forward)."""
        for f in self.forwards:
            before = f.write_errors_now()
            try:
                f.transport.write(raw)
            except (OSError, RuntimeError, KeyError, AttributeError) as exc:  # never stop the reader
                f.counts["write_errors"] += 1
                log.debug("forward %s: write failed: %r", f.url, exc)
                continue
            failed = f.write_errors_now() - before
            f.counts["write_errors"] += failed
            f.counts["out"] += 0 if failed else 1

    # --- forwards → vehicle -------------------------------------------------------------------

    def _reader(self) -> None:
        while self._running:
            try:
                self._read_once()
            except Exception:  # the forwards' reader must survive anything; bugs are logged
                log.exception("forward reader error")

    def _read_once(self) -> None:
        per = 0.02 / max(1, len(self.forwards))
        for f in self.forwards:
            try:
                f.transport.wait(per)
                data = f.transport.read()
            except (OSError, ValueError) as exc:
                log.debug("forward %s: read failed: %r", f.url, exc)
                continue
            if data:
                self._received(f, data)
        if self._threaded:
            self.pump()

    def _received(self, f: _Forward, data: bytes) -> None:
        msgs = f.codec.decode(data)
        with self._lock:
            for m in msgs:
                f.counts["in"] += 1
                kind = classify(m)
                raw = self._admit(f, m, kind)
                if raw is None:
                    continue
                if len(self._inbound) >= INBOUND_CAPACITY:
                    f.counts["inbound_dropped"] += 1
                    continue
                self._inbound.append((f, raw, kind is Kind.MODE_CHANGE))

    def _admit(self, f: _Forward, m: MAVLinkMessage, kind: Kind) -> bytes | None:
        """The message's bytes when it may go to the vehicle, else None (counted)."""
        if kind is Kind.RATE_REQUEST:
            f.counts["rate_requests_refused"] += 1
            return None
        if kind is Kind.SETPOINT and self._commanding():
            f.counts["setpoints_refused"] += 1
            return None
        if kind is Kind.MODE_CHANGE:
            f.counts["mode_changes"] += 1
            mode = requested_copter_mode(m)
            self.pilot_switch.pilot(mode, self._now())
            log.info("forward %s: the pilot's mode change to %s", f.url, mode.value)
        return bytes(m.get_msgbuf())

    def pump(self) -> int:
        """Send the forwards' admitted messages to the vehicle; how many went."""
        send = self._send
        n = 0
        while send is not None:
            with self._lock:
                if not self._inbound:
                    break
                f, raw, mode_change = self._inbound.popleft()
                f.counts["passed"] += 1
            send(raw)
            if mode_change:
                self._after_mode()
            n += 1
        return n

    # --- health -------------------------------------------------------------------------------

    def counters(self) -> dict[str, int]:
        """Totals over the forwards, named ``forward_<what>`` (for ``LinkHealth.counters``)."""
        with self._lock:
            out: dict[str, int] = {}
            for f in self.forwards:
                for k, v in f.counts.items():
                    out[f"forward_{k}"] = out.get(f"forward_{k}", 0) + v
                out["forward_bad_bytes"] = out.get("forward_bad_bytes", 0) + f.codec.bad_bytes
            return out

    def status(self) -> list[dict[str, object]]:
        """Per forward: its URL and counters (the run report)."""
        with self._lock:
            return [dict(url=f.url, bad_bytes=f.codec.bad_bytes, **f.counts) for f in self.forwards]
