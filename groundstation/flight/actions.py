"""The supervisor's link actions (set mode, arm, disarm, take off) carried out off the flight loop.

They block (a COMMAND_LONG waits for its ACK), so the loop never runs one: in real time a worker
thread does, in order; in lockstep they run on the cooperative clock's worker between iterations
(simulated time goes on while one waits), or at once on a plain clock. Each result comes back
through :meth:`ActionRunner.results` for the loop to hand to the supervisor, in its own iteration.
"""

from __future__ import annotations

import functools
import logging
import queue
import threading
from collections.abc import Iterator

from groundstation.flight.clock import CooperativeClock
from groundstation.flight.types import Action, ActionKind
from groundstation.ports import Clock, CommandRejected, CommandResult, LinkError, VehicleLink

log = logging.getLogger(__name__)


class ActionRunner:
    def __init__(self, link: VehicleLink, clock: Clock, *, lockstep: bool):
        self._link = link
        self._clock = clock
        self._lockstep = lockstep
        self._actions: queue.Queue[Action | None] = queue.Queue()
        self._results: queue.Queue[tuple[Action, CommandResult]] = queue.Queue()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()

    def start(self) -> None:
        """Real time: start the worker thread."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._worker, name="link-commands", daemon=True)
            self._thread.start()

    def stop(self, timeout_s: float = 5.0) -> None:
        """The worker ends after the action it is carrying out, the queued ones are not run
        (bounded wait)."""
        self._stop.set()
        self._actions.put(None)
        if self._thread is not None:
            self._thread.join(timeout=timeout_s)
            self._thread = None

    def submit(self, action: Action) -> None:
        if not self._lockstep:
            self._actions.put(action)
        elif isinstance(self._clock, CooperativeClock):  # runs between iterations, on sim time
            self._clock.submit(functools.partial(self._run_and_report, action))
        else:
            self._run_and_report(action)

    def results(self) -> Iterator[tuple[Action, CommandResult]]:
        """The results that came back, in the order they came, until none is left (one that
        comes back while the caller handles the others is yielded too)."""
        while True:
            try:
                yield self._results.get_nowait()
            except queue.Empty:
                return

    def _run_and_report(self, action: Action) -> None:
        self._results.put((action, self._execute(action)))

    def _worker(self) -> None:
        while not self._stop.is_set():
            action = self._actions.get()
            if action is None:
                return
            self._run_and_report(action)

    def _execute(self, a: Action) -> CommandResult:
        cmds = self._link.commands
        try:
            if a.kind is ActionKind.SET_MODE and a.mode is not None:
                return cmds.set_mode(a.mode)
            if a.kind is ActionKind.ARM:
                return cmds.arm()
            if a.kind is ActionKind.DISARM:
                return cmds.disarm(force=a.force)
            if a.kind is ActionKind.TAKEOFF:
                return cmds.takeoff(a.value)
        except CommandRejected as exc:
            return CommandResult(False, exc.result, exc.reasons or (str(exc),))
        except LinkError as exc:
            return CommandResult(False, None, (str(exc),))
        except Exception as exc:  # a driver bug must not kill the worker
            log.exception("link action %s failed", a.kind.value)
            return CommandResult(False, None, (f"{type(exc).__name__}: {exc}",))
        return CommandResult(False, None, ("unsupported action",))
