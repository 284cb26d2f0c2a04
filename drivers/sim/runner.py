"""Steps the simulated world and its autopilot emulator, in lockstep or in real time.

- Lockstep: :meth:`SimRunner.advance_to` steps physics ticks until ``world.t_s >= t_s``, calling
  ``emulator.update()`` after every tick and the frame sink for every delivered camera frame; no
  sleeping. :class:`RunnerClock` is a ``groundstation.ports.Clock`` on simulated time whose
  ``sleep`` advances the runner, so a driver waiting for an ACK in lockstep moves the world forward.
- Real time: :meth:`SimRunner.start_realtime` starts one thread that keeps ``world.t_s`` on the
  monotonic clock (``t_wall = realtime_epoch_s + t_s / speed``), sleeping between ticks. When the
  machine cannot keep up by more than ``max_lag_s`` the schedule slips (counted), rather than
  running a burst of ticks faster than real time. The world then stood still for the slip, but the
  vehicle's clock must not: a real autopilot's clock never stops, and a clock that fell behind the
  wall clock by every slip put the autopilot's time stamps that far into the past on the ground
  (issue 14 §6: 0.3 s and more on two busy cores, the flow went ``no_attitude``). The emulator's
  ``clock_slip_s`` gets the slips' total, which its reported clock adds: a stall is the gap in the
  stream it really is, not a step of the vehicle's clock.

``runner.lock`` is held while stepping: hold it to read the world from another thread.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import Any

from groundstation.config.sim import LinkFaultKind

log = logging.getLogger(__name__)

FrameSink = Callable[[Any], None]


class SimRunner:
    def __init__(self, world: Any, emulator: Any | None, frame_sink: FrameSink | None = None):
        self.world = world
        self.emulator = emulator
        self.frame_sink = frame_sink
        self.lock = threading.RLock()
        self.ticks = 0
        self.slips = 0
        """real time: times the schedule was given up because stepping fell behind"""
        self.max_lag_s = 0.25
        self.lag_s = 0.0
        """real time: how far the world was behind the wall clock at the last tick"""
        self.slipped_s = 0.0
        """real time: the simulated time the slips gave up, in total"""
        self.error: BaseException | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._epoch_s: float | None = None
        self._speed = 1.0
        self._rt_last = 0.0

    # --- lockstep -----------------------------------------------------------------------------

    def step(self, n: int = 1) -> None:
        """``n`` physics ticks, each followed by the emulator's update and frame delivery."""
        w, emu, sink = self.world, self.emulator, self.frame_sink
        with self.lock:
            for _ in range(n):
                w.step(1)
                self.ticks += 1
                if emu is not None:
                    emu.update()
                frames = w.pop_frames()
                if sink is not None:
                    for f in frames:
                        sink(f)

    def advance_to(self, t_s: float) -> None:
        """Step until ``world.t_s >= t_s`` (within a nanosecond)."""
        w = self.world
        with self.lock:
            n = int((t_s - w.t_s) / w.dt_s + 1.0 - 1e-6)
            if n > 0:
                self.step(n)

    def clock(self) -> RunnerClock:
        return RunnerClock(self)

    # --- real time ----------------------------------------------------------------------------

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    @property
    def realtime_epoch_s(self) -> float | None:
        """Monotonic time at which ``world.t_s`` was (or would have been) 0, in real-time mode."""
        return self._epoch_s

    def start_realtime(self, speed: float = 1.0) -> None:
        if self.running:
            return
        self._speed = float(speed)
        self._stop.clear()
        with self.lock:
            self._epoch_s = time.monotonic() - self.world.t_s / self._speed
        self._thread = threading.Thread(target=self._run, name="sim-runner", daemon=True)
        self._thread.start()

    def inject_fault(self, kind: str, duration_s: float) -> float:
        """A fault from the world's time now: ``video`` (a cut) or a link fault, ``telemetry`` or
        ``silent`` (:class:`~groundstation.config.sim.LinkFaultKind`); returns its start (world
        time)."""
        if not 0.0 < duration_s <= 3600.0:
            raise ValueError(f"duration_s {duration_s} outside (0, 3600] s")
        with self.lock:
            if kind == "video":
                return float(self.world.cut_video(duration_s))
            if self.emulator is None:
                raise ValueError("no autopilot emulator")
            return float(self.emulator.inject_link_fault(LinkFaultKind(kind), duration_s))

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None

    def _run(self) -> None:
        w, emu = self.world, self.emulator
        if emu is not None and hasattr(emu, "realtime_clock"):
            # the autopilot's own clock between ticks (answers TIMESYNC like a continuous clock)
            emu.realtime_clock = self.realtime_now
        try:
            while not self._stop.is_set():
                assert self._epoch_s is not None
                now = time.monotonic()
                target = (now - self._epoch_s) * self._speed
                lag = target - w.t_s
                if lag > self.max_lag_s:
                    self.slips += 1
                    with self.lock:
                        self._epoch_s = now - w.t_s / self._speed
                        self.slipped_s += lag
                        if emu is not None and hasattr(emu, "clock_slip_s"):
                            emu.clock_slip_s = self.slipped_s
                    log.debug("sim runner slipped %.3f s", lag)
                    continue
                n = int(lag / w.dt_s + 1e-9)  # floor: the world never runs ahead of the wall clock
                if n > 0:
                    self.lag_s = lag
                    self.step(n)
                    continue
                wake = self._epoch_s + (w.t_s + w.dt_s) / self._speed
                dt = wake - time.monotonic()
                if dt > 0.02:
                    self._stop.wait(dt)
                elif dt > 0:
                    time.sleep(dt)
        except Exception as exc:  # the thread must say why it died; the owner sees runner.error
            self.error = exc
            log.exception("simulation runner stopped")
        finally:
            if emu is not None and hasattr(emu, "realtime_clock"):
                emu.realtime_clock = None

    def realtime_now(self) -> float:
        """The vehicle's clock now, in real-time mode: the world's time plus the slips' total (the
        emulator's ``clock_s``), ahead of it by what the wall clock says but by at most
        ``max_lag_s``, and never back. Unbounded, a runner stalled on a loaded machine (1.3 s seen)
        ran this clock, which answers TIMESYNC, that far ahead of the telemetry's and, when the
        schedule then slipped, back by as much: the ground station took it for a vehicle reboot.
        The slips' total keeps it continuous through a slip (the lag given up is added to it)."""
        t_w = float(self.world.t_s)
        if self._epoch_s is None:
            return t_w + self.slipped_s
        wall = (time.monotonic() - self._epoch_s) * self._speed
        t = min(max(t_w, wall), t_w + self.max_lag_s * self._speed) + self.slipped_s
        self._rt_last = max(self._rt_last, t)
        return self._rt_last


class RunnerClock:
    """Simulated time as a ``groundstation.ports.Clock``: ``now()`` is ``world.t_s`` (plus
    ``epoch_s``), ``sleep(dt)`` advances the runner by ``dt`` (lockstep runs only)."""

    def __init__(self, runner: SimRunner, epoch_s: float = 0.0):
        self.runner = runner
        self.epoch_s = epoch_s

    def now(self) -> float:
        return self.epoch_s + float(self.runner.world.t_s)

    def sleep(self, dt_s: float) -> None:
        if dt_s > 0.0:
            self.runner.advance_to(self.runner.world.t_s + dt_s)
