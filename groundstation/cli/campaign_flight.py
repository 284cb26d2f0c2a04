"""One campaign run: a headless lockstep flight on the built-in simulator, its report.

The function the Dask workers call (by reference: a worker needs this package installed). Its
per-run time limit is on the wall clock: the flight loop checks it on every tick and stops the run
with :class:`RunTimeout`, which the engine records as the run's error.
"""

from __future__ import annotations

import time
from typing import Any

import cv2

from groundstation.cli.session import close_run, plan_duration_s, start_sim_flight
from groundstation.config import Config
from groundstation.flight.loop import FlightApp


class RunTimeout(RuntimeError):
    """The run took longer than its wall-clock limit."""


def fly_lockstep(cfg: Config, timeout_s: float = float("inf")) -> dict[str, Any]:
    """The report of one scripted lockstep flight (what ``groundstation sim --lockstep --report``
    writes), stopped with :class:`RunTimeout` after ``timeout_s`` of wall time."""
    cv2.setNumThreads(1)  # as the CLI does: one flight per worker process, one OpenCV thread
    t0 = time.monotonic()
    deadline = t0 + timeout_s

    def check(app: FlightApp) -> None:
        if time.monotonic() > deadline:
            raise RunTimeout(f"timed out after {timeout_s:g} s of wall time at sim time "
                             f"{app.clock.now():.1f} s")

    run = sim = None
    try:
        run, sim = start_sim_flight(cfg, lockstep=True, scenario=cfg.name, on_tick=check)
        check(run.app)
        run.run_lockstep(plan_duration_s(cfg))
        return run.report()
    finally:
        close_run(run, sim)
