"""Dashboard benchmark: the flight loop's tick time (FlightApp.stats.loop_ms) with the dashboard and
0 vs 3 headless browser tabs open, side by side.

Target (issue 7): with three tabs open the loop's p99 rises by <= 10 % (against 0 tabs).

The simulator flies the scenario in real time over real sockets (MAVLink/UDP, MJPEG video); the
flight is armed, taken off and engaged through FlightApp.request, then measurement windows of
``--window`` seconds rotate through the conditions "no dashboard", "dashboard, 0 tabs" and
"dashboard, 3 tabs" ``--repeats`` times (interleaved, the order rotating between repeats, so
slow drifts of a shared machine hit every condition alike). Reported: per condition the medians
over its windows of the loop's p50 and p99,
the dashboard thread's CPU share, the process and chromium CPU. Chromium runs on the last CPU and
this process on the others (headless chromium renders the 3D view with software WebGL, which on a
small machine would otherwise compete with the flight loop for the same cores); pages open with
``?fixedDpr=0.5``.

Run: .venv/bin/python benchmarks/bench_dashboard.py [--repeats 5] [--window 10]
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
import statistics
import sys
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from groundstation.config import load_scenario  # noqa: E402
from groundstation.flight.fsm import FlightState  # noqa: E402
from groundstation.flight.requests import Request, RequestKind  # noqa: E402
from tests.web.headless import Browser, browser_cpus, chromium_missing, open_sim_flight, wait_for  # noqa: E402
from web import start_dashboard  # noqa: E402

CONDITIONS = ("no dashboard", "0 tabs", "3 tabs")


def _cpu_ticks() -> tuple[int, dict[int, int]]:
    """CPU clock ticks so far of this process and of each chromium process."""
    me = 0
    chrome: dict[int, int] = {}
    for pid in os.listdir("/proc"):
        if not pid.isdigit():
            continue
        try:
            with open(f"/proc/{pid}/stat") as f:
                stat = f.read()
            with open(f"/proc/{pid}/cmdline", "rb") as f:
                cmd = f.read()
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[1].split()
        ticks = int(fields[11]) + int(fields[12])
        if int(pid) == os.getpid():
            me = ticks
        elif b"chromium" in cmd:
            chrome[int(pid)] = ticks
    return me, chrome


def _thread_ticks() -> dict[str, int]:
    """CPU clock ticks so far per Python thread name (threads of one name summed)."""
    names = {t.native_id: t.name for t in threading.enumerate()}
    out: dict[str, int] = {}
    for tid in os.listdir("/proc/self/task"):
        try:
            with open(f"/proc/self/task/{tid}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        name = names.get(int(tid), "(native)")
        name = name.split(" (")[0].rstrip("_0123456789-") or name
        out[name] = out.get(name, 0) + int(fields[11]) + int(fields[12])
    return out


def fly(app, cfg) -> None:
    """Into FOLLOWING from wherever the flight is (a failsafe may have landed it meanwhile)."""
    st = app.fsm.state
    if st is FlightState.FOLLOWING:
        return
    if st in (FlightState.HOLD, FlightState.CLIMB, FlightState.TAKEOFF):
        with contextlib.suppress(AssertionError):
            wait_for(lambda: app.fsm.state in (FlightState.FOLLOWING, FlightState.HOVER), 10, "")
    if app.fsm.state in (
        FlightState.LANDING,
        FlightState.ABORTED,
        FlightState.ARMED,
        FlightState.DISARMED,
    ):
        app.request(Request(RequestKind.LAND, source="bench"))
        wait_for(lambda: app.fsm.state in (FlightState.READY, FlightState.CONNECTED), 90, "landed")
    steps = []
    if app.fsm.state in (FlightState.READY, FlightState.CONNECTED):
        wait_for(lambda: app.fsm.state is FlightState.READY, 60, "READY")
        steps += [(RequestKind.ARM, FlightState.ARMED), (RequestKind.TAKEOFF, FlightState.HOVER)]
    if app.fsm.state is not FlightState.FOLLOWING:
        steps.append((RequestKind.ENGAGE, FlightState.FOLLOWING))
    for kind, state in steps:
        res = app.request(Request(kind, source="bench"))
        if not res.accepted:
            raise SystemExit(f"{kind.value} refused: {res.reason}")
        wait_for(lambda s=state: app.fsm.state is s, 60, state.value)
        if kind is RequestKind.TAKEOFF:
            time.sleep(cfg.flight.settle_s)


def measure(app, window_s: float, dash) -> dict[str, float]:
    n0 = len(app.stats.loop_ms)
    me0, ch0 = _cpu_ticks()
    th0 = _thread_ticks()
    st = dash.stats if dash is not None else None
    dc0, pl0, im0 = (st.cpu_s, st.plot_updates, st.images) if st is not None else (0.0, 0, 0)
    t0 = time.monotonic()
    time.sleep(window_s)
    dt = time.monotonic() - t0
    me1, ch1 = _cpu_ticks()
    th1 = _thread_ticks()
    hz = os.sysconf("SC_CLK_TCK")
    ms = np.asarray(app.stats.loop_ms[n0:])
    return {
        "p50": float(np.percentile(ms, 50)),
        "p99": float(np.percentile(ms, 99)),
        "n": len(ms),
        "proc_cpu": (me1 - me0) / hz / dt,
        "chrome_cpu": sum(v - ch0.get(p, 0) for p, v in ch1.items()) / hz / dt,
        "dash_cpu": ((st.cpu_s if st is not None else 0.0) - dc0) / dt,
        "plot_hz": ((st.plot_updates if st is not None else 0) - pl0) / dt,
        "image_hz": ((st.images if st is not None else 0) - im0) / dt,
        "following": float(app.fsm.state is FlightState.FOLLOWING),
        "threads": {k: (v - th0.get(k, 0)) / hz / dt for k, v in th1.items()},
        "samples": ms,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="paper-experiment")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--window", type=float, default=10.0, help="seconds per measurement window")
    ap.add_argument("--tabs", type=int, default=3)
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    why = chromium_missing()
    if why:
        print(f"skipped: {why}")
        return 0
    bcpu = browser_cpus()
    if bcpu:
        os.sched_setaffinity(0, set(os.sched_getaffinity(0)) - bcpu)  # before any thread starts
    cfg = load_scenario(args.scenario, ["flight.follow_time_s=3600"])
    flight = open_sim_flight(cfg, cfg.link.connect_timeout_s)
    browser = Browser(cpus=bcpu)
    results: dict[str, list[dict[str, float]]] = {c: [] for c in CONDITIONS}
    dash = None
    try:
        fly(flight.app, cfg)
        print(
            f"following; {args.repeats} x {len(CONDITIONS)} windows of {args.window:g} s "
            f"(chromium on CPUs {sorted(bcpu) if bcpu else 'all'})",
            flush=True,
        )
        for r in range(args.repeats):
            order = CONDITIONS[r % 3 :] + CONDITIONS[: r % 3]  # each condition leads once in 3
            for cond in order:
                fly(flight.app, cfg)
                pages = []
                if cond != "no dashboard":
                    dash = start_dashboard(flight.app, cfg.web, port=0)
                    if cond == "3 tabs":
                        pages = [browser.page(dash.url) for _ in range(args.tabs)]
                    time.sleep(2.0)  # settle after loading
                m = measure(flight.app, args.window, dash)
                results[cond].append(m)
                state = flight.app.fsm.state.value
                print(
                    f"  [{r + 1}] {cond:<13} loop p50 {m['p50']:6.2f} ms  p99 {m['p99']:6.2f} ms  "
                    f"n {m['n']:4d}  process {m['proc_cpu']:.2f} cores  dashboard thread "
                    f"{m['dash_cpu']:.3f}  plots {m['plot_hz']:4.1f} Hz  camera "
                    f"{m['image_hz']:4.1f} Hz  chromium {m['chrome_cpu']:.2f}  "
                    + ("following" if m["following"] else f"NOT following: {state}"),
                    flush=True,
                )
                busy = sorted(m["threads"].items(), key=lambda kv: -kv[1])[:6]
                print("      threads: " + ", ".join(f"{k} {v:.2f}" for k, v in busy), flush=True)
                for p in pages:
                    p.close()
                if dash is not None:
                    dash.stop()
                    dash = None
    finally:
        if dash is not None:
            dash.stop()
        browser.close()
        flight.stop()
    med = {
        c: {
            k: statistics.median(m[k] for m in ms) for k in ms[0] if k not in ("threads", "samples")
        }
        for c, ms in results.items()
    }
    print("\nmedians over windows")
    print(
        f"{'condition':<14}{'loop p50 ms':>12}{'loop p99 ms':>13}{'dash thread':>13}{'process':>9}"
        f"{'chromium':>10}{'plots Hz':>10}{'camera Hz':>11}"
    )
    for c in CONDITIONS:
        m = med[c]
        print(
            f"{c:<14}{m['p50']:>12.2f}{m['p99']:>13.2f}{m['dash_cpu']:>13.3f}{m['proc_cpu']:>9.2f}"
            f"{m['chrome_cpu']:>10.2f}{m['plot_hz']:>10.1f}{m['image_hz']:>11.1f}"
        )
    pooled = {c: np.concatenate([m["samples"] for m in ms]) for c, ms in results.items()}
    print("\npooled over all windows of a condition")
    for c in CONDITIONS:
        p50, p99 = np.percentile(pooled[c], [50, 99])
        print(f"{c:<14}{p50:>12.2f}{p99:>13.2f}   ({len(pooled[c])} ticks)")
    p99 = {c: float(np.percentile(pooled[c], 99)) for c in CONDITIONS}
    rise = med["3 tabs"]["p99"] / med["0 tabs"]["p99"] - 1.0
    rise_pooled = p99["3 tabs"] / p99["0 tabs"] - 1.0
    base = p99["3 tabs"] / p99["no dashboard"] - 1.0
    print(
        f"\np99 rise, 3 tabs vs 0 tabs: {rise * 100:+.1f} % (medians of windows), "
        f"{rise_pooled * 100:+.1f} % (pooled); target <= +10 %. 3 tabs vs no dashboard: "
        f"{base * 100:+.1f} % (pooled)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
