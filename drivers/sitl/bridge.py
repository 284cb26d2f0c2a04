"""The JSON physics backend: answers SITL's servo packets with the world's state, in lock-step.

    with JsonBridge(cfg, BridgeOptions(udp_port=9002)) as bridge:  # binds UDP, MJPEG server
        bridge.start()                                             # the physics thread
        ... bridge.mjpeg_url, bridge.status(), bridge.latest_truth() ...

One thread owns the physics: it blocks on the UDP socket, and for each datagram from SITL (which
sends from an ephemeral port; we answer to the sender's address):

1. parses it (:mod:`drivers.sitl.protocol`; a bad datagram is counted and ignored),
2. classifies its frame_count (:mod:`drivers.sitl.lockstep`): a new frame steps the physics once; a
   resent frame is answered with the previous reply without stepping; a smaller frame_count (SITL
   restarted) resets the physics to its initial state first,
3. replies with the state (timestamp = the world's time, which SITL's clock follows), held until
   the wall clock reaches it (:mod:`drivers.sitl.pacing`; SITL is told ``no_time_sync``),
4. hands camera frames whose delivery time has come to a second thread that JPEG-encodes and
   serves them (:class:`drivers.sim.mjpeg.MjpegServer`), so encoding never delays a reply. Frames
   are rendered at their capture tick (25 Hz of simulated time) inside the world's step and go out
   at the wall time of their delivery (capture + the scenario's latency and jitter).

Truth samples (one per camera capture, stamped with the wall time of their tick on the monotonic
clock) go to an optional ``truth_sink`` for the run report.
"""

from __future__ import annotations

import logging
import queue
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from drivers.sim.mjpeg import MjpegServer
from drivers.sim.world import SimFrame, TruthState
from drivers.sitl.lockstep import FrameKind, Lockstep, LockstepCounters
from drivers.sitl.pacing import Pacer, RealtimeMeter
from drivers.sitl.physics import SitlModel, SitlPhysics
from drivers.sitl.protocol import ProtocolError, encode_state, parse_servo_packet
from groundstation.config import Config

log = logging.getLogger(__name__)

#: SITL's JSON port for instance 0; instance N uses JSON_PORT + 10 N
JSON_PORT = 9002


@dataclass(frozen=True)
class BridgeOptions:
    host: str = "127.0.0.1"
    udp_port: int = JSON_PORT
    """the port SITL sends servo packets to (9002 + 10 x instance); 0 = any free port (tests)"""
    frame_rate_hz: float = 1200.0
    """the physics step until SITL's first packet says otherwise (SIM_RATE_HZ)"""
    mjpeg_host: str = "127.0.0.1"
    mjpeg_port: int = 0
    """0 = a free port (see :attr:`JsonBridge.mjpeg_url`)"""
    mjpeg: bool = True
    model: SitlModel = field(default_factory=SitlModel)
    pace: bool = True
    """keep simulated time on the wall clock ourselves and tell SITL not to (``no_time_sync``);
    False = SITL paces with its --speedup (and keeps any lag above 0.1 s for good)"""
    speedup: float = 1.0
    warm_up: bool = True
    """build the camera's texture levels for 0-3 m above the start before serving"""
    max_lag_s: float = 2.0
    """pacing: further behind the wall clock than this, give the lag up (a slip, counted)"""


@dataclass
class BridgeCounters:
    packets: int = 0
    bad_packets: int = 0
    replies: int = 0
    channels: int = 0
    """16 or 32 (the last packet's)"""
    frame_rate_hz: int = 0
    """the last packet's frame_rate"""
    frames_published: int = 0
    resets: int = 0
    lockstep: LockstepCounters = field(default_factory=LockstepCounters)
    step_us_max: float = 0.0
    """longest time from a packet's arrival to its reply (µs)"""
    last_error: str = ""


@dataclass(frozen=True, slots=True)
class TruthSample:
    """The truth at a camera capture, on the ground's monotonic clock."""

    t_mono_s: float
    truth: TruthState


TruthSink = Callable[[TruthSample], None]


class JsonBridge:
    """See the module docstring."""

    def __init__(self, cfg: Config, options: BridgeOptions = BridgeOptions(), *,
                 truth_sink: TruthSink | None = None) -> None:
        self.cfg = cfg
        self.options = options
        self.truth_sink = truth_sink
        self._lockstep = Lockstep()
        self.counters = BridgeCounters(lockstep=self._lockstep.counters)
        self.physics = SitlPhysics(cfg, options.frame_rate_hz, options.model)
        if options.warm_up:
            self.physics.warm_up()
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self._sock.bind((options.host, options.udp_port))
        except OSError:
            self._sock.close()
            raise
        self._sock.settimeout(0.2)
        self.udp_port: int = self._sock.getsockname()[1]
        self.mjpeg: MjpegServer | None = None
        if options.mjpeg:
            self.mjpeg = MjpegServer(options.mjpeg_host, options.mjpeg_port,
                                     quality=cfg.sim.camera.jpeg_quality)
        self._frames: queue.SimpleQueue[SimFrame | None] = queue.SimpleQueue()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._last_reply: bytes | None = None
        self._last_captured = self.physics.world.frames_captured
        self._truth_lock = threading.Lock()
        self._latest_truth: TruthSample | None = None
        self.collision_reported = False
        self.collision_t_mono_s: float | None = None
        """monotonic time when the physics recorded the first collision"""
        self.pacer = Pacer(options.speedup, options.max_lag_s)
        self.meter = RealtimeMeter()
        self._stepped = False
        self.error: BaseException | None = None
        self.sitl_address: tuple[str, int] | None = None

    # --- lifecycle --------------------------------------------------------------------------------

    @property
    def mjpeg_url(self) -> str | None:
        return None if self.mjpeg is None else self.mjpeg.url

    def start(self) -> None:
        if self._threads:
            return
        for target, name in ((self._serve, "sitl-physics"), (self._publish, "sitl-video")):
            th = threading.Thread(target=target, name=name, daemon=True)
            th.start()
            self._threads.append(th)
        log.info("JSON physics backend on udp %s:%d", self.options.host, self.udp_port)

    def stop(self) -> None:
        self._stop.set()
        self._frames.put(None)
        for th in self._threads:
            th.join(timeout=5.0)
        self._threads.clear()
        self._sock.close()
        if self.mjpeg is not None:
            self.mjpeg.stop()

    def __enter__(self) -> JsonBridge:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # --- the physics thread -------------------------------------------------------------------

    def _serve(self) -> None:
        sock = self._sock
        try:
            while not self._stop.is_set():
                try:
                    data, addr = sock.recvfrom(256)
                except TimeoutError:
                    continue
                except OSError:
                    if self._stop.is_set():
                        return
                    raise
                reply = self.handle(data, addr)
                if reply is not None:
                    if self.options.pace and self._stepped:
                        wait = self.pacer.delay(self.physics.t_s)
                        if wait > 0.0:
                            self._stop.wait(wait)
                    self.counters.replies += 1
                    sock.sendto(reply, addr)
        except Exception as exc:  # the owner sees bridge.error; SITL then waits and resends
            self.error = exc
            self.counters.last_error = f"{type(exc).__name__}: {exc}"
            log.exception("JSON physics backend stopped")

    def handle(self, data: bytes, addr: tuple[str, int] | None = None) -> bytes | None:
        """One datagram in, the reply out (None: nothing to send). Called by the physics thread;
        tests call it directly."""
        t0 = time.perf_counter()
        c = self.counters
        c.packets += 1
        try:
            pkt = parse_servo_packet(data)
        except ProtocolError as exc:
            c.bad_packets += 1
            c.last_error = str(exc)
            if c.bad_packets <= 5 or c.bad_packets % 1000 == 0:
                log.warning("ignored datagram from %s: %s (%d so far)", addr, exc, c.bad_packets)
            return None
        c.channels = pkt.channels
        c.frame_rate_hz = pkt.frame_rate_hz
        if addr is not None and addr != self.sitl_address:
            log.info("SITL at %s:%d (%d channels, %d Hz)", addr[0], addr[1], pkt.channels,
                     pkt.frame_rate_hz)
            self.sitl_address = addr
        kind = self._lockstep.classify(pkt.frame_count)
        self._stepped = kind is not FrameKind.RESEND
        if kind is FrameKind.RESEND:
            return self._last_reply
        if kind is FrameKind.RESTART:
            log.warning("SITL frame_count went back to %d: ArduPilot restarted, resetting the "
                        "physics", pkt.frame_count)
            self.reset(pkt.frame_rate_hz)
        elif self.physics.steps == 0 and pkt.frame_rate_hz > 0 and abs(
                pkt.frame_rate_hz - self.physics.frame_rate_hz) > 1.0:
            log.info("SITL frame rate %d Hz: rebuilding the physics at that rate",
                     pkt.frame_rate_hz)
            self.reset(pkt.frame_rate_hz)
        elif kind is FrameKind.GAP and c.lockstep.gaps <= 5:
            log.warning("SITL frames %d missed before frame %d", c.lockstep.frames_missed,
                        pkt.frame_count)
        phys = self.physics
        phys.step(pkt.pwm_us)
        reply = encode_state(phys.state(no_time_sync=self.options.pace))
        self._last_reply = reply
        w = phys.world
        if w.collision is not None and self.collision_t_mono_s is None:
            self.collision_t_mono_s = self.wall_time_of(w.collision.t_s)
        if w.frames_captured != self._last_captured:
            self._last_captured = w.frames_captured
            self._on_capture(w.truth)
        for f in phys.pop_frames():
            self._frames.put(f)
        dt_us = (time.perf_counter() - t0) * 1e6
        if dt_us > c.step_us_max:
            c.step_us_max = dt_us
        return reply

    def wall_time_of(self, t_sim_s: float) -> float:
        """Monotonic time at which the simulation is (was) at ``t_sim_s`` (pacing on), else now."""
        return self.pacer.wall_time_of(t_sim_s) if self.options.pace else time.monotonic()

    def reset(self, frame_rate_hz: float | None = None) -> None:
        """Back to the initial state (a restarted SITL)."""
        rate = float(frame_rate_hz) if frame_rate_hz else self.physics.frame_rate_hz
        self.physics = SitlPhysics(self.cfg, rate, self.options.model)
        self._last_captured = self.physics.world.frames_captured
        self._last_reply = None
        self.pacer.reset()
        self.collision_reported = False
        self.collision_t_mono_s = None
        self.counters.resets += 1

    def _on_capture(self, truth: TruthState) -> None:
        sample = TruthSample(self.wall_time_of(truth.t_s), truth)
        with self._truth_lock:
            self._latest_truth = sample
        if truth.collided and not self.collision_reported:
            self.collision_reported = True
            col = self.physics.world.collision
            log.warning("collision: %s", col.reason if col else "?")
        if self.truth_sink is not None:
            self.truth_sink(sample)

    def latest_truth(self) -> TruthSample | None:
        with self._truth_lock:
            return self._latest_truth

    # --- the video thread ---------------------------------------------------------------------

    def _publish(self) -> None:
        while True:
            f = self._frames.get()
            if f is None or self._stop.is_set():
                return
            if self.mjpeg is not None:
                try:
                    self.mjpeg.publish(f)
                    self.counters.frames_published += 1
                except Exception:  # a bad frame must not stop the stream
                    log.exception("publishing frame %d failed", f.seq)

    def status(self) -> dict[str, Any]:
        """Counters and the world's camera/collision summary, JSON-ready (also samples the
        real-time meter: call it periodically)."""
        c = self.counters
        ls = c.lockstep
        w = self.physics.world
        col = w.collision
        if c.packets:
            self.meter.sample(self.physics.t_s)
        return {
            "realtime_factor": self.meter.factor(), "realtime_factor_10s": self.meter.factor(10.0),
            "packets": c.packets, "bad_packets": c.bad_packets, "replies": c.replies,
            "channels": c.channels, "frame_rate_hz": c.frame_rate_hz, "steps": ls.steps,
            "resends": ls.resends, "restarts": ls.restarts, "gaps": ls.gaps,
            "frames_missed": ls.frames_missed, "resets": c.resets, "slips": self.pacer.slips,
            "lag_s": round(self.pacer.lag_s, 4), "frames_published": c.frames_published,
            "step_us_max": round(c.step_us_max, 1), "t_sim_s": self.physics.t_s,
            "last_error": c.last_error, "frames_captured": int(w.frames_captured),
            "frames_dropped": int(w.frames_dropped), "hover_throttle": self.physics.hover_throttle,
            "collision": None if col is None else {
                "t_sim_s": float(col.t_s), "t_mono_s": self.collision_t_mono_s,
                "reason": col.reason, "speed_mps": float(col.speed_mps),
                "p_ned": [float(x) for x in col.p_ned]},
        }
