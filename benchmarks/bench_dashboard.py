"""Dashboard benchmark (issue 14 §5): what the dashboard costs the flight loop and what the page gets,
with 0, 1 and 2 headless browser tabs open, side by side.

The simulator flies the scenario in real time over real sockets (MAVLink/UDP, MJPEG video); the
flight is armed, taken off and engaged through FlightApp.request, then measurement windows of
``--window`` seconds go there and back through the conditions: no dashboard, 0 tabs, 1 tab,
2 tabs, 2 tabs, 1 tab, 0 tabs, no dashboard (a drift of the shared machine's load hits every
condition alike; a tab is opened once per pass: on two busy cores a tab took 35-138 s to load at load
averages of 8-14). The failsafe hold lasts 3 s and the scenario's scripted video cuts are off, so a
stall of a starved machine does not land the flight at once. One dashboard serves a pass; the
first tab opens with the login URL and takes control, the second watches. ``--save FILE`` adds
the windows to a JSON file and reports over all of them, so that passes of a few minutes each can
be combined; ``--report FILE`` only prints the table of such a file.

Reported per window and as medians over the windows of a condition:
- the flight loop's tick time (FlightApp.stats.loop_ms) p50 and p99, and p99 pooled over windows;
- CPU in cores: the whole process, the dashboard's threads (its update thread plus viser's server
  and callback threads: every thread started with the dashboard), chromium;
- rates sent by the server (plot refreshes, camera frames) and achieved in the browser: per tab,
  redraws of each uplot canvas per second (median over the plots) and changes of the camera
  image per second, against ``web.plot_rate_hz`` and ``web.image_rate_hz``;
- the confirmation modal: click → modal in the DOM and painted (the next animation frame),
  measured in the page (event time to performance.now()), after each window (``--modals`` times),
  in the tab in control. The vehicle is airborne, where Arm is disabled, so it is the Disarm
  button's modal, the same path as Arm's (TabControls._confirm: the click's callback builds the
  modal in that tab); Cancel closes it.

Chromium runs on the last CPU and this process on the others; pages open with ``?fixedDpr=0.5``
(tests/web/headless.py). Target: opening two tabs moves the loop p99 by <= 10 % (2 tabs vs 0).

Run: nice -n 5 .venv/bin/python benchmarks/bench_dashboard.py [--window 10] [--save runs.json]
"""

from __future__ import annotations

import argparse
import contextlib
import faulthandler
import json
import logging
import os
import signal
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
from tests.web.headless import (  # noqa: E402
    Browser,
    browser_cpus,
    chromium_missing,
    click,
    open_sim_flight,
    wait_for,
)
from web import start_dashboard  # noqa: E402

CONDITIONS = ("no dashboard", "0 tabs", "1 tab", "2 tabs")
TABS = {"no dashboard": 0, "0 tabs": 0, "1 tab": 1, "2 tabs": 2}
TOKEN = "bench-operator"
MODAL = "Disarm the vehicle?"

# counters in the page: redraws per uplot canvas (uplot clears its canvas once per draw), changes
# of the camera image's blob URL; then one click -> modal measurement at a time
HOOKS = """() => {
  if (window.__gsb) return;
  const g = window.__gsb = {draws: new Map(), n: 0, imgs: 0, click: null, modal: null};
  const clear = CanvasRenderingContext2D.prototype.clearRect;
  CanvasRenderingContext2D.prototype.clearRect = function (...a) {
    const c = this.canvas;
    if (c && c.closest && c.closest('.uplot')) {
      if (!c.__gsb) c.__gsb = 'p' + (g.n++);
      g.draws.set(c.__gsb, (g.draws.get(c.__gsb) || 0) + 1);
    }
    return clear.apply(this, a);
  };
  new MutationObserver((ms) => {
    for (const m of ms) if (m.target.tagName === 'IMG' && m.target.src.startsWith('blob:')) g.imgs++;
  }).observe(document.body, {attributes: true, attributeFilter: ['src'], subtree: true});
}"""
COUNTS = ("() => ({t: performance.now(), imgs: window.__gsb.imgs, "
          "draws: Object.fromEntries(window.__gsb.draws)})")
ARM_MODAL = """(title) => {
  const g = window.__gsb;
  g.click = null; g.modal = null;
  document.addEventListener('click', (e) => { g.click = e.timeStamp; }, {capture: true, once: true});
  const mo = new MutationObserver((ms) => {
    for (const m of ms) for (const n of m.addedNodes) {
      if (g.modal === null && n.textContent && n.textContent.includes(title)) {
        mo.disconnect();
        g.modal = -1;
        requestAnimationFrame(() => { g.modal = performance.now(); });
        return;
      }
    }
  });
  mo.observe(document.body, {childList: true, subtree: true});
}"""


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


def _thread_ticks() -> dict[int, tuple[str, int]]:
    """Per native thread id of this process: (Python thread name, CPU clock ticks so far)."""
    names = {t.native_id: t.name for t in threading.enumerate()}
    out: dict[int, tuple[str, int]] = {}
    for tid in os.listdir("/proc/self/task"):
        try:
            with open(f"/proc/self/task/{tid}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        name = names.get(int(tid), "(native)")
        name = name.split(" (")[0].rstrip("_0123456789-") or name
        out[int(tid)] = (name, int(fields[11]) + int(fields[12]))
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
        t_end = time.monotonic() + 90.0
        while kind is RequestKind.ENGAGE and not res.accepted and time.monotonic() < t_end:
            # the flow must have been usable for a while: on a starved machine it drops out
            time.sleep(0.2)
            if app.fsm.state is FlightState.HOVER:  # HOLD: the flow is back in a moment, or not
                res = app.request(Request(kind, source="bench"))
        if not res.accepted:
            raise RuntimeError(f"{kind.value} refused: {res.reason} ({_last(app)})")
        try:
            wait_for(lambda s=state: app.fsm.state is s, 90, state.value)
        except AssertionError as e:
            raise RuntimeError(f"{e} ({_last(app)})") from None
        if kind is RequestKind.TAKEOFF:
            time.sleep(cfg.flight.settle_s)


def _last(app) -> str:
    return "; ".join(f"{t.old.value} -> {t.new.value}: {t.reason}" for t in app.fsm.transitions[-3:])


def fly_retrying(app, cfg, tries: int = 3) -> None:
    """:func:`fly`, again after a failsafe on the way (a starved machine can land the flight)."""
    for i in range(tries):
        try:
            fly(app, cfg)
            return
        except (RuntimeError, AssertionError) as e:
            print(f"      (not following yet: {e})", flush=True)
            if i == tries - 1:
                raise


def open_tabs(browser: Browser, dash, n: int, have: int = 0) -> list:
    """Tabs ``have``+1 .. ``n``; the first signed in by the login URL and in control, the others
    watching."""
    pages = []
    for i in range(have, n):
        t0 = time.monotonic()
        if i == 0:
            page = browser.page(dash.login_url)
            page.wait_for_function("() => !location.search.includes('token=')", timeout=60_000)
            acc = page.locator("[data-testid=access]")
            wait_for(lambda a=acc: "UNLOCKED" in a.inner_text() or "IN CONTROL" in a.inner_text(),
                     60, "the tab unlocked")
            if "IN CONTROL" not in acc.inner_text():
                click(page.get_by_role("button", name="Take control", exact=True))
            wait_for(lambda a=acc: "IN CONTROL" in a.inner_text(), 60, "the tab in control")
        else:
            page = browser.page(dash.url)
        page.evaluate(HOOKS)
        pages.append(page)
        print(f"      (tab {i + 1} open in {time.monotonic() - t0:.1f} s)", flush=True)
    return pages


def modal_ms(page) -> float | None:
    """Click Disarm, wait for its confirmation modal, Cancel: click → modal painted, in ms."""
    page.evaluate(ARM_MODAL, MODAL)
    click(page.get_by_role("button", name="Disarm", exact=True))
    page.get_by_text(MODAL).wait_for(timeout=60_000)
    with contextlib.suppress(AssertionError):
        wait_for(lambda: (page.evaluate("() => window.__gsb.modal") or -1) > 0, 10, "a frame")
    g = page.evaluate("() => [window.__gsb.click, window.__gsb.modal]")
    click(page.get_by_role("button", name="Cancel", exact=True))
    page.get_by_text(MODAL).wait_for(state="detached", timeout=60_000)
    if g[0] is None or g[1] is None or g[1] <= 0:
        return None
    return float(g[1] - g[0])


def page_rates(before: dict, after: dict) -> tuple[float, float]:
    """(median over the plots of redraws/s, camera image changes/s) between two COUNTS."""
    dt = (after["t"] - before["t"]) / 1e3
    draws = [(v - before["draws"].get(k, 0)) / dt for k, v in after["draws"].items()]
    return (statistics.median(draws) if draws else 0.0), (after["imgs"] - before["imgs"]) / dt


def measure(app, window_s: float, dash, pages, own: set[int]) -> dict:
    st = dash.stats if dash is not None else None
    c0 = [p.evaluate(COUNTS) for p in pages]  # a page's own clock: a starved page answers late
    n0 = len(app.stats.loop_ms)
    pl0, im0 = (st.plot_updates, st.images) if st is not None else (0, 0)
    me0, ch0 = _cpu_ticks()
    th0 = _thread_ticks()
    t0 = time.monotonic()
    time.sleep(window_s)
    dt = time.monotonic() - t0
    pl1, im1 = (st.plot_updates, st.images) if st is not None else (0, 0)
    n1 = len(app.stats.loop_ms)
    me1, ch1 = _cpu_ticks()
    th1 = _thread_ticks()
    c1 = [p.evaluate(COUNTS) for p in pages]
    hz = os.sysconf("SC_CLK_TCK")
    ms = np.asarray(app.stats.loop_ms[n0:n1])
    threads: dict[str, float] = {}
    server = 0.0
    for tid, (name, ticks) in th1.items():
        cpu = (ticks - th0.get(tid, (name, 0))[1]) / hz / dt
        threads[name] = threads.get(name, 0.0) + cpu
        if dash is not None and tid not in own:
            server += cpu
    rates = [page_rates(a, b) for a, b in zip(c0, c1, strict=True)]
    nan = float("nan")
    return {
        "p50": float(np.percentile(ms, 50)),
        "p99": float(np.percentile(ms, 99)),
        "n": len(ms),
        "proc_cpu": (me1 - me0) / hz / dt,
        "server_cpu": server,
        "chrome_cpu": sum(v - ch0.get(p, 0) for p, v in ch1.items()) / hz / dt,
        "plot_hz": (pl1 - pl0) / dt,
        "image_hz": (im1 - im0) / dt,
        "page_plot_hz": statistics.median(r[0] for r in rates) if rates else nan,
        "page_image_hz": statistics.median(r[1] for r in rates) if rates else nan,
        "following": float(app.fsm.state is FlightState.FOLLOWING),
        "threads": threads,
        "samples": ms,
    }


def _f(v: float, fmt: str) -> str:
    return "—" if v != v else format(v, fmt)


def _print_window(r: int, cond: str, m: dict, mods: list[float], state: str) -> None:
    print(
        f"  [{r + 1}] {cond:<12} loop p50 {m['p50']:5.2f} p99 {m['p99']:6.2f} ms "
        f"n {m['n']:4d} | cpu process {m['proc_cpu']:.2f} dashboard "
        f"{m['server_cpu']:.3f} chromium {m['chrome_cpu']:.2f} | plots "
        f"{m['plot_hz']:4.1f}/{_f(m['page_plot_hz'], '4.1f')} Hz camera "
        f"{m['image_hz']:4.1f}/{_f(m['page_image_hz'], '4.1f')} Hz (sent/page) | "
        f"modal {' '.join(f'{x:.0f}' for x in mods) if mods else '—'} ms"
        + ("" if m["following"] else f" | left FOLLOWING: {state}"),
        flush=True,
    )
    busy = sorted(m["threads"].items(), key=lambda kv: -kv[1])[:6]
    print("      threads: " + ", ".join(f"{k} {v:.2f}" for k, v in busy), flush=True)


def _save(path: Path, m: dict) -> None:
    old = json.loads(path.read_text()) if path.exists() else []
    w = dict(m, samples=[float(x) for x in m["samples"]])
    path.write_text(json.dumps([*old, w]))


def report(windows: list[dict], cfg) -> None:
    """The table over ``windows`` (of this run and of earlier ones saved with --save)."""
    conditions = [c for c in CONDITIONS if any(w["cond"] == c for w in windows)]
    keys = ("p50", "p99", "proc_cpu", "server_cpu", "chrome_cpu", "plot_hz", "page_plot_hz",
            "image_hz", "page_image_hz")
    by = {c: [w for w in windows if w["cond"] == c] for c in conditions}
    med = {c: {k: statistics.median(m[k] for m in ms) for k in keys} for c, ms in by.items()}
    p99 = {c: float(np.percentile(np.concatenate([m["samples"] for m in ms]), 99))
           for c, ms in by.items()}
    left = sum(1 for w in windows if not w["following"])
    if left:
        print(f"\n{left} window(s) left FOLLOWING even when measured again (counted all the same)")
    print("\nmedians over the windows of each condition")
    print("| condition | windows (in FOLLOWING throughout) | loop p50 ms | loop p99 ms | "
          "p99 pooled ms | process CPU | "
          "dashboard CPU | chromium CPU | plots sent / in page Hz | camera sent / in page Hz | "
          "modal ms (n) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for c in conditions:
        m = med[c]
        mods = [x for w in by[c] for x in w["modal_ms"]]
        mod = f"{statistics.median(mods):.0f} ({len(mods)})" if mods else "—"
        print(
            f"| {c} | {len(by[c])} ({sum(1 for w in by[c] if w['following'])}) | {m['p50']:.2f} | "
            f"{m['p99']:.2f} | {p99[c]:.2f} | "
            f"{m['proc_cpu']:.2f} | {m['server_cpu']:.3f} | {m['chrome_cpu']:.2f} | "
            f"{m['plot_hz']:.1f} / {_f(m['page_plot_hz'], '.1f')} | {m['image_hz']:.1f} / "
            f"{_f(m['page_image_hz'], '.1f')} | {mod} |"
        )
    print(f"(configured: plots {cfg.web.plot_rate_hz:g} Hz, camera {cfg.web.image_rate_hz:g} Hz; "
          "CPU in cores)")
    for c in ("1 tab", "2 tabs"):
        if c not in med or "0 tabs" not in med:
            continue
        rise = med[c]["p99"] / med["0 tabs"]["p99"] - 1.0
        rise_pooled = p99[c] / p99["0 tabs"] - 1.0
        base = (f"; vs no dashboard {(p99[c] / p99['no dashboard'] - 1.0) * 100:+.1f} % (pooled)"
                if "no dashboard" in p99 else "")
        print(
            f"loop p99, {c} vs 0 tabs: {rise * 100:+.1f} % (medians of windows), "
            f"{rise_pooled * 100:+.1f} % (pooled){base}"
            + ("; target <= +10 %" if c == "2 tabs" else "")
        )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="paper-experiment")
    ap.add_argument("--repeats", type=int, default=1, help="passes through the sequence")
    ap.add_argument("--window", type=float, default=10.0, help="seconds per measurement window")
    ap.add_argument("--settle", type=float, default=2.0, help="seconds between opening and measuring")
    ap.add_argument("--modals", type=int, default=2, help="modal timings after each tab window")
    ap.add_argument("--conditions", nargs="+", default=list(CONDITIONS), choices=CONDITIONS)
    ap.add_argument("--save", type=Path, help="JSON file: this run's windows are added to it and "
                    "the table is over all of them (runs of a few minutes, combined)")
    ap.add_argument("--report", type=Path, help="only print the table of a --save file")
    args = ap.parse_args()
    if args.report is not None:
        report(json.loads(args.report.read_text()), load_scenario(args.scenario))
        return 0
    # there and back (no dashboard, 0, 1, 2, 2, 1, 0, no dashboard): a drift of the machine's load
    # during a pass hits every condition alike, and a tab is opened only once per pass
    seq = [c for c in CONDITIONS + CONDITIONS[::-1] if c in args.conditions]
    faulthandler.register(signal.SIGUSR1, all_threads=True)  # kill -USR1 <pid>: where it is
    logging.basicConfig(level=logging.WARNING)
    logging.getLogger("websockets").setLevel(logging.WARNING)
    why = chromium_missing()
    if why:
        print(f"skipped: {why}")
        return 0
    bcpu = browser_cpus()
    if bcpu:
        os.sched_setaffinity(0, set(os.sched_getaffinity(0)) - bcpu)  # before any thread starts
    # a stall of the starved machine holds level a little longer before it lands (as
    # bench_reaction.py --tolerant); no scripted video cuts
    cfg = load_scenario(args.scenario, ["flight.follow_time_s=3600", "failsafe.hold_s=3.0",
                                        "sim.camera.dropouts=[]"])
    flight = open_sim_flight(cfg)
    browser = Browser(cpus=bcpu)
    windows: list[dict] = []
    dash = None
    pages: list = []
    own: set[int] = set()
    t_start = time.monotonic()
    try:
        fly_retrying(flight.app, cfg)
        print(
            f"following; {args.repeats} x {len(seq)} windows of {args.window:g} s "
            f"(chromium on CPUs {sorted(bcpu) if bcpu else 'all'}; load average "
            f"{os.getloadavg()[0]:.1f})",
            flush=True,
        )
        for r in range(args.repeats):
            for cond in seq:
                for attempt in range(2):  # once more when the flight left FOLLOWING meanwhile
                    fly_retrying(flight.app, cfg)
                    want = TABS[cond]
                    while len(pages) > want:
                        pages.pop().close()
                    if cond == "no dashboard" and dash is not None:
                        dash.stop()
                        dash = None
                    if cond != "no dashboard" and dash is None:
                        own = set(_thread_ticks())
                        dash = start_dashboard(flight.app, cfg.web, port=0, token=TOKEN)
                    if len(pages) < want:
                        pages += open_tabs(browser, dash, want, len(pages))
                    time.sleep(args.settle)
                    n_tr = len(flight.app.fsm.transitions)
                    m = measure(flight.app, args.window, dash, pages, own)
                    m["following"] = bool(m["following"] and len(flight.app.fsm.transitions) == n_tr)
                    if m["following"] or attempt == 1:
                        break
                    print(f"  [{r + 1}] {cond}: left FOLLOWING ({_last(flight.app)}); again",
                          flush=True)
                mods = (modal_ms(pages[0]) for _ in range(args.modals if pages else 0))
                m["modal_ms"] = [v for v in mods if v is not None]
                m["cond"] = cond
                m["load"] = os.getloadavg()[0]
                windows.append(m)
                _print_window(r, cond, m, m["modal_ms"], flight.app.fsm.state.value)
                if args.save is not None:  # after every window: a run cut short keeps its windows
                    _save(args.save, m)
    finally:
        for p in pages:
            with contextlib.suppress(Exception):
                p.close()
        if dash is not None:
            dash.stop()
        browser.close()
        flight.stop()
    print(f"({time.monotonic() - t_start:.0f} s in all; load average now {os.getloadavg()[0]:.1f})")
    if args.save is not None:
        windows = json.loads(args.save.read_text())
        print(f"{len(windows)} windows in {args.save}")
    report(windows, cfg)
    return 0


if __name__ == "__main__":
    sys.exit(main())
