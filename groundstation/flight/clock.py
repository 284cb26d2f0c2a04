"""A lockstep clock that lets blocking link commands run without stopping the flight loop.

In a lockstep run one thread owns the simulated time: sleeping advances the simulation. A link
command such as a mode change blocks until the autopilot acknowledges it; run inline, it would stop
the flight loop (no targets, no failsafe checks) for as long. :class:`CooperativeClock` runs such
commands on a worker thread that takes turns with the main thread: the worker runs only while the
main thread waits for it, and a ``sleep`` on the worker hands control back until simulated time has
reached its wake-up time. Exactly one thread runs at a time, at points fixed by simulated time, so a
run stays a deterministic function of its seed.
"""

from __future__ import annotations

import logging
import threading
from collections import deque
from collections.abc import Callable

from groundstation.ports import Clock

log = logging.getLogger(__name__)


class CooperativeClock:
    """Wraps the simulator's clock (``base.sleep`` advances the world)."""

    def __init__(self, base: Clock) -> None:
        self.base = base
        self._cv = threading.Condition()
        self._turn = "main"
        self._wake: float | None = None
        """the worker wants to run at or after this time (None: idle)"""
        self._jobs: deque[Callable[[], None]] = deque()
        self._closed = False
        self._thread = threading.Thread(target=self._worker, name="lockstep-commands", daemon=True)
        self._thread.start()

    def now(self) -> float:
        return self.base.now()

    def submit(self, job: Callable[[], None]) -> None:
        """Run ``job`` on the worker, starting at the main thread's next sleep."""
        self._jobs.append(job)
        if self._wake is None:
            self._wake = self.now()

    def sleep(self, dt_s: float) -> None:
        if threading.current_thread() is self._thread:
            self._yield_to_main(self.now() + max(dt_s, 0.0))
            return
        t_end = self.now() + max(dt_s, 0.0)
        while True:
            self._run_worker_if_due()
            now = self.now()
            if now >= t_end - 1e-12:
                return
            target = t_end if self._wake is None else min(t_end, max(self._wake, now))
            before = now
            self.base.sleep(max(target - now, 1e-9))
            if self.now() <= before:  # the base clock did not move: avoid spinning
                return

    def close(self) -> None:
        with self._cv:
            self._closed = True
            self._turn = "worker"
            self._cv.notify_all()

    # --- turn taking --------------------------------------------------------------------------

    def _run_worker_if_due(self) -> None:
        if self._wake is None or self._wake > self.now() + 1e-12:
            return
        with self._cv:
            self._turn = "worker"
            self._cv.notify_all()
            self._cv.wait_for(lambda: self._turn == "main")

    def _yield_to_main(self, wake: float) -> None:
        with self._cv:
            self._wake = wake
            self._turn = "main"
            self._cv.notify_all()
            self._cv.wait_for(lambda: self._turn == "worker")

    def _worker(self) -> None:
        while True:
            with self._cv:
                self._cv.wait_for(lambda: self._turn == "worker")
                if self._closed:
                    return
            while self._jobs:
                job = self._jobs.popleft()
                try:
                    job()
                except Exception:  # a job's failure is reported by the job itself
                    log.exception("lockstep command failed")
            with self._cv:
                self._wake = None
                self._turn = "main"
                self._cv.notify_all()
