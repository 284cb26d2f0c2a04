"""How responsive a dashboard tab is in headless chromium on this machine, per refresh-rate profile.

Per profile (``default``: the configured web rates; ``light``: the rates the browser tests use,
tests/web/test_dashboard_browser.py LIGHT), on the simulator in real time with a connected flight:
the time two tabs take to load (up to the ABORT button), then, with both open, the round trip of a
trivial script call (``page.evaluate("1")``, which waits for the page's main thread) every 0.5 s
for ``--window`` seconds (median, p90, max), then the load time of a third tab. This is what a click
waits for; it is what made the browser tests fail on two busy cores.

Run: .venv/bin/python benchmarks/bench_page.py [--window 30] [default light]
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from groundstation.config import load_scenario  # noqa: E402
from tests.web.headless import Browser, chromium_missing, open_sim_flight  # noqa: E402
from tests.web.test_dashboard_browser import LIGHT  # noqa: E402
from web import start_dashboard  # noqa: E402

PROFILES: dict[str, dict[str, float]] = {"default": {}, "light": LIGHT}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("profiles", nargs="*", default=["default", "light"], choices=sorted(PROFILES))
    ap.add_argument("--window", type=float, default=30.0, help="s of script round trips")
    args = ap.parse_args()
    if (why := chromium_missing()) is not None:
        sys.exit(why)
    logging.getLogger("websockets").setLevel(logging.WARNING)
    cfg = load_scenario("paper-experiment")
    flight = open_sim_flight(cfg)
    browser = Browser()
    rows = []
    try:
        for name in args.profiles:
            dash = start_dashboard(flight.app, dataclasses.replace(cfg.web, **PROFILES[name]),
                                   port=0, token="bench")
            url = dash.url
            loads = []
            pages = []
            for _ in range(2):
                t0 = time.monotonic()
                pages.append(browser.page(url))
                loads.append(time.monotonic() - t0)
            time.sleep(5.0)
            rtt = []
            t_end = time.monotonic() + args.window
            while time.monotonic() < t_end:
                for p in pages:
                    t0 = time.monotonic()
                    p.evaluate("1")
                    rtt.append(time.monotonic() - t0)
                time.sleep(0.5)
            t0 = time.monotonic()
            pages.append(browser.page(url))
            loads.append(time.monotonic() - t0)
            rtt.sort()
            rows.append((name, loads, statistics.median(rtt), rtt[int(0.9 * (len(rtt) - 1))],
                         rtt[-1]))
            for p in pages:
                p.close()
            dash.stop()
    finally:
        browser.close()
        flight.stop()
    print(f"{'profile':8s} {'tab loads (s)':>20s} {'script round trip (ms): median':>32s} "
          f"{'p90':>6s} {'max':>6s}")
    for name, loads, med, p90, mx in rows:
        print(f"{name:8s} {' / '.join(f'{x:.1f}' for x in loads):>20s} {med * 1e3:32.0f} "
              f"{p90 * 1e3:6.0f} {mx * 1e3:6.0f}")


if __name__ == "__main__":
    main()
