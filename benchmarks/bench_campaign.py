"""Campaign benchmark: throughput of the Dask engine with 1 and 2 local workers, and its overhead
per run against calling the flight function directly (target <= 5 %).

Run: .venv/bin/python benchmarks/bench_campaign.py [--runs N] [--follow S]

The same N short lockstep flights (paper-experiment, 160x120 camera, S s of following, seeds 1..N)
are flown (a) one after the other by calling the flight function in this process, (b) on a
LocalCluster of one worker process, (c) on one of two. Runs per minute count from the first
submission to the last row written (the cluster's start-up and the workers' import of the flight
code are printed apart; this script imports it before timing (a) as well). The engine's overhead
per run is (b)'s wall time per run against (a)'s. Medians of the per-run wall times are printed. The
machine's load average is printed too: on a shared machine the figures move with it.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from groundstation.campaign import ResultStore, expand, parse_spec, run_campaign, warm_up  # noqa: E402
from groundstation.cli.campaign_flight import fly_lockstep  # noqa: E402


def _points(n: int, follow_s: float):
    raw = {"name": "bench", "scenario": "paper-experiment",
           "set": [f"flight.follow_time_s={follow_s}", "flight.settle_s=0.5", "camera.width_px=160",
                   "camera.height_px=120"],
           "axis": [{"key": "sim.seed", "values": list(range(1, n + 1))}]}
    return expand(parse_spec(raw))


def _on_cluster(points, workers: int) -> tuple[float, float, list[float]]:
    """(cluster start-up s, campaign wall s, per-run wall s in the workers)."""
    from distributed import Client, LocalCluster

    t0 = time.perf_counter()
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None)
    client = Client(cluster)
    warm_up(client, fly_lockstep)  # the workers import the flight code, as the direct case did
    startup = time.perf_counter() - t0
    try:
        with tempfile.TemporaryDirectory() as d:
            store = ResultStore(Path(d))
            s = run_campaign(client, fly_lockstep, points, store, campaign="bench", timeout_s=3600.0)
            walls = [r["wall_s"] for r in store.read().to_pylist()]
            errors = [r["error"] for r in store.read().to_pylist() if r["error"]]
            if errors:
                raise SystemExit(f"a benchmark run failed: {errors[0]}")
    finally:
        client.close()
        cluster.close()
    return startup, s.wall_s, walls


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=4, help="flights per configuration (default 4)")
    ap.add_argument("--follow", type=float, default=3.0, help="seconds of following per flight")
    args = ap.parse_args()
    points = _points(args.runs, args.follow)
    print(f"{args.runs} flights per case, follow {args.follow:g} s; load average before "
          f"{os.getloadavg()[0]:.2f}", flush=True)

    direct = []
    t0 = time.perf_counter()
    for p in points:
        t = time.perf_counter()
        rep = fly_lockstep(p.cfg)
        direct.append(time.perf_counter() - t)
        assert rep["exit_reason"] == "completed", rep["exit_reason"]
    direct_total = time.perf_counter() - t0
    print(f"direct call:  median {statistics.median(direct):.2f} s per run, "
          f"{60.0 * len(points) / direct_total:.2f} runs/min", flush=True)

    results = {}
    for n in (1, 2):
        startup, wall, walls = _on_cluster(points, n)
        results[n] = wall
        print(f"{n} worker{'s' if n > 1 else ' '}:    cluster start {startup:.2f} s, campaign {wall:.1f} s, "
              f"{60.0 * len(points) / wall:.2f} runs/min, median {statistics.median(walls):.2f} s per run "
              f"in the worker", flush=True)
    per_run_engine = results[1] / len(points)
    per_run_direct = direct_total / len(points)
    print(f"throughput ratio 2/1 workers: {results[1] / results[2]:.2f}")
    print(f"engine overhead per run (1 worker vs direct): {per_run_engine - per_run_direct:+.2f} s "
          f"({100.0 * (per_run_engine / per_run_direct - 1.0):+.1f} %; target <= 5 %)")
    print(f"load average after {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
