"""Run a flight-envelope campaign (many seeded lockstep flights) on a Dask cluster.

Every run's configuration is built and validated before anything starts (an unknown key or an
out-of-range value: exit 2). Without ``--scheduler`` a LocalCluster of ``--workers`` processes (one
thread each) runs the flights; with it, an existing cluster does. Rows go to OUT/runs/ as each run
finishes and are gathered into OUT/results.parquet at the end (also after an interrupt).
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
from pathlib import Path
from typing import Any

from groundstation.campaign import (
    ResultStore,
    expand,
    load_spec,
    pending_points,
    run_campaign,
    warm_up,
)
from groundstation.cli.campaign_flight import fly_lockstep
from groundstation.cli.exits import ExitCode


def register(p: argparse.ArgumentParser) -> None:
    p.add_argument("spec", type=Path, help="campaign TOML (configs/campaigns/NAME.toml)")
    p.add_argument("--scheduler", metavar="tcp://HOST:8786", help="an existing Dask scheduler")
    p.add_argument("--workers", type=int, default=None,
                   help="LocalCluster worker processes (default: the cores); ignored with --scheduler")
    p.add_argument("--out", type=Path, default=None, help="result folder (default: campaigns/NAME)")
    p.add_argument("--resume", action="store_true", help="skip the runs that already have a row")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config value of every run (dotted key), repeatable")
    p.add_argument("--timeout", type=float, default=None, help="per-run wall-clock limit, s "
                   "(default: the spec's timeout_s)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


class _Bar:
    def __init__(self, total: int, initial: int, enabled: bool) -> None:
        from tqdm import tqdm

        self.bar = tqdm(total=total, initial=initial, unit="run", disable=not enabled,
                        file=sys.stderr, dynamic_ncols=True)
        self.bar.set_postfix(failures=0)
        self._done = 0

    def update(self, done: int, failures: int) -> None:
        self.bar.update(done - self._done)
        self._done = done
        self.bar.set_postfix(failures=failures)

    def close(self) -> None:
        self.bar.close()


def make_client(scheduler: str | None, workers: int | None) -> tuple[Any, Any]:
    """(client, cluster): the given scheduler's, or a new LocalCluster's (cluster None otherwise)."""
    from distributed import Client, LocalCluster

    if scheduler:
        return Client(scheduler, timeout="20s"), None
    if workers is not None and workers < 1:
        raise SystemExit("--workers: at least 1")
    n = workers or os.cpu_count() or 1
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None)
    return Client(cluster), cluster


def run(args: argparse.Namespace) -> int:
    if args.workers is not None and args.workers < 1:
        print("--workers: at least 1", file=sys.stderr)
        return ExitCode.USAGE
    spec = load_spec(args.spec, args.overrides)
    points = expand(spec)  # every configuration validated before anything runs
    timeout_s = args.timeout if args.timeout is not None else spec.timeout_s
    if timeout_s <= 0:
        raise SystemExit("--timeout: must be > 0")
    out = args.out or Path("campaigns") / spec.name
    store = ResultStore(out)
    if not args.resume and store.done_keys():
        print(f"{out} already holds results: give --resume to continue it, or another --out",
              file=sys.stderr)
        return ExitCode.USAGE
    todo = pending_points(points, store, args.resume)
    skipped = len(points) - len(todo)
    print(f"campaign {spec.name}: {len(points)} runs ({skipped} already done), "
          f"timeout {timeout_s:g} s per run, results in {out}", flush=True)
    summary = None
    bar = None
    client = cluster = None

    def on_term(*_: object) -> None:  # a batch system's stop: as Ctrl-C, the finished rows kept
        raise KeyboardInterrupt

    old_term = signal.signal(signal.SIGTERM, on_term)
    try:
        if todo:
            client, cluster = make_client(args.scheduler, args.workers)
            where = args.scheduler or f"LocalCluster, {len(client.scheduler_info()['workers'])} workers"
            print(f"cluster: {where}", flush=True)
            warm_up(client, fly_lockstep)
            bar = _Bar(len(points), skipped, enabled=not args.no_progress)
            summary = run_campaign(client, fly_lockstep, todo, store, campaign=spec.name,
                                   timeout_s=timeout_s, skipped=skipped, progress=bar)
    finally:
        signal.signal(signal.SIGTERM, old_term)
        if bar is not None:
            bar.close()
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
        path = store.consolidate()
        if path is not None:
            print(f"results: {path}", file=sys.stderr)
    if summary is not None:
        rate = summary.done / summary.wall_s * 60.0 if summary.wall_s > 0 else float("nan")
        tally = ", ".join(f"{k} {v}" for k, v in sorted(summary.outcomes.items()))
        print(f"{summary.done} runs in {summary.wall_s:.0f} s ({rate:.1f} runs/min), "
              f"{summary.failures} failed; outcomes: {tally}", flush=True)
    return ExitCode.OK
