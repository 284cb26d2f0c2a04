"""Helpers shared by the browser tests and benchmarks/bench_dashboard.py.

- :func:`open_sim_flight`: the built-in simulator on real sockets (MAVLink over UDP, MJPEG video)
  with a connected, running flight application (groundstation.cli.session).
- :class:`Browser`: Debian chromium, headless, through Playwright (recipe of shared/VISER.md).
  Chromium is confined to one CPU (the last) when the machine has several, so its software WebGL
  does not starve the simulator and the flight loop on a small machine; pages are opened with
  ``?fixedDpr=0.5`` (viser renders the 3D view at half resolution: software WebGL is fill-bound).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
import time
import warnings
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--no-sandbox",
    # WebGL and compositing both on SwiftShader in the GPU process. With --disable-gpu the
    # compositor is software and reads every WebGL frame back on the page's main thread
    # (GLES2::ReadPixels was 9 of 12 s of it in a trace): clicks then waited seconds, once 30 s.
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--ignore-gpu-blocklist",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
ARTIFACTS = Path(__file__).resolve().parents[2] / "artifacts" / "web"
PAGE_QUERY = "?fixedDpr=0.5"


def chromium_missing() -> str | None:
    """Why the browser tests cannot run here, or None."""
    if not os.path.exists(CHROMIUM):
        return (
            f"{CHROMIUM} not found: install Debian chromium (apt-get install -y chromium; "
            "`make test` does it)"
        )
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return "the python package playwright is not installed (pip install -e '.[test]')"
    return None


@dataclass
class SimFlight:
    cfg: Any
    sim: Any
    app: Any

    def stop(self) -> None:
        self.app.stop()
        self.sim.stop()


def open_sim_flight(cfg: Any) -> SimFlight:
    """Simulator (real time, real sockets, its own process) plus a connected, started FlightApp;
    no plan runs: the page is the operator."""
    from groundstation.cli.session import start_sim_flight

    run, sim = start_sim_flight(cfg, lockstep=False)
    return SimFlight(cfg, sim, run.app)


@contextlib.contextmanager
def _cpu_affinity(cpus: set[int] | None) -> Iterator[None]:
    """Run the body (and the processes it spawns) on ``cpus``; this thread's mask is restored."""
    if not cpus or not hasattr(os, "sched_setaffinity"):
        yield
        return
    old = os.sched_getaffinity(0)
    try:
        os.sched_setaffinity(0, cpus)
        yield
    finally:
        os.sched_setaffinity(0, old)


def browser_cpus() -> set[int] | None:
    cpus = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
    return {cpus[-1]} if len(cpus) >= 2 else None


class Browser:
    """One headless chromium (persistent context = fresh profile) for several pages."""

    def __init__(
        self, viewport: tuple[int, int] = (1280, 800), cpus: set[int] | None = None
    ) -> None:
        from playwright.sync_api import sync_playwright

        self._dir = tempfile.mkdtemp(prefix="gs-chromium-")
        with _cpu_affinity(cpus if cpus is not None else browser_cpus()):
            self._pw = sync_playwright().start()
            self.ctx = self._pw.chromium.launch_persistent_context(
                self._dir,
                executable_path=CHROMIUM,
                headless=True,
                args=CHROMIUM_ARGS,
                viewport={"width": viewport[0], "height": viewport[1]},
            )
        # two busy cores: a page may stall for seconds behind the simulator and the flight loop
        self.ctx.set_default_timeout(60_000)
        self._first = self.ctx.pages[0] if self.ctx.pages else None

    def page(self, url: str) -> Any:
        """A new tab on the dashboard, once its controls are there."""
        if self._first is not None:
            page, self._first = self._first, None
        else:
            page = self.ctx.new_page()
        page.goto(url + ("&" + PAGE_QUERY[1:] if "?" in url else PAGE_QUERY))
        # a second tab on a saturated machine: 97 s measured (load average 14-20 on two cores)
        page.get_by_role("button", name="ABORT → LAND").wait_for(timeout=240_000)
        return page

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.ctx.close()
        with contextlib.suppress(Exception):
            self._pw.stop()
        shutil.rmtree(self._dir, ignore_errors=True)


def click(locator: Any) -> None:
    """Click a dashboard control. No control navigates, so Playwright is told not to wait for
    navigations afterwards: that wait is one more round trip to a busy page's main thread, and it
    is where a click once hung for 30 s."""
    locator.click(no_wait_after=True)


def screenshot(page: Any, name: str, timeout_s: float = 30.0) -> Path | None:
    """A PNG of the page in artifacts/web/ (None when it could not be taken in ``timeout_s``).
    A screenshot is an artifact, not an assertion: it waits for a frame of the page, which a
    page rendering in software on a saturated machine may not give for a minute (seen with load
    averages of 14 on two cores); the test goes on without it."""
    from playwright.sync_api import TimeoutError as PlaywrightTimeout

    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    path = ARTIFACTS / f"{name}.png"
    try:
        page.screenshot(path=str(path), timeout=timeout_s * 1e3)
    except PlaywrightTimeout:
        warnings.warn(f"no screenshot {name}: the page gave no frame in {timeout_s:g} s", stacklevel=2)
        return None
    return path


def wait_for(cond: Callable[[], Any], timeout_s: float, what: str, period_s: float = 0.1) -> Any:
    """Poll ``cond`` until it returns something truthy; AssertionError naming ``what`` if not."""
    t_end = time.monotonic() + timeout_s
    while True:
        v = cond()
        if v:
            return v
        if time.monotonic() > t_end:
            raise AssertionError(f"timed out after {timeout_s:g} s waiting for {what}")
        time.sleep(period_s)
