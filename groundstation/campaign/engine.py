"""Running a campaign's runs on a Dask cluster (``dask.distributed``), one task per run.

The flight itself is a function given by the caller (the CLI composes it from the simulator and the
flight application; this package imports neither): ``fly(cfg, timeout_s) -> report``, importable by
the workers (Dask sends it by reference). It runs on the workers; every finished task becomes a row
written at once (:class:`~groundstation.campaign.results.ResultStore`). A task that raised, timed
out (the flight function's own wall-clock limit) or whose worker died is a row with its error: the
campaign goes on.
"""

from __future__ import annotations

import importlib
import logging
import time
import traceback
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

from distributed import Client, Future, wait

from groundstation.campaign.results import ResultStore, make_row
from groundstation.campaign.spec import RunPoint
from groundstation.config import Config

log = logging.getLogger(__name__)

FlyFn = Callable[[Config, float], Mapping[str, Any]]


class Progress(Protocol):
    def update(self, done: int, failures: int) -> None: ...


@dataclass
class CampaignSummary:
    total: int
    skipped: int
    done: int = 0
    failures: int = 0
    outcomes: dict[str, int] = field(default_factory=dict)
    wall_s: float = 0.0


def execute(fly: FlyFn, cfg: Config, timeout_s: float) -> dict[str, Any]:
    """The task run on a worker: the flight, its wall time and the worker; an exception becomes
    the ``error`` text (so the row records it, with the worker's traceback)."""
    from distributed import get_worker

    try:
        worker = get_worker().address
    except ValueError:
        worker = ""
    t0 = time.perf_counter()
    try:
        report = dict(fly(cfg, timeout_s))
        return {"report": report, "wall_s": time.perf_counter() - t0, "error": "", "worker": worker}
    except Exception as exc:  # the row says what went wrong; the campaign goes on
        tb = traceback.format_exc(limit=6)
        log.warning("run failed on %s: %s", worker, exc)
        return {"report": None, "wall_s": time.perf_counter() - t0,
                "error": f"{type(exc).__name__}: {exc}\n{tb}", "worker": worker}


def _import(module: str) -> None:
    importlib.import_module(module)


def warm_up(client: Client, fly: FlyFn) -> float:
    """Import the flight function's module on every worker now (seconds taken), so that the first
    run of each worker does not pay for it in its wall time."""
    t0 = time.perf_counter()
    client.run(_import, fly.__module__)
    return time.perf_counter() - t0


def pending_points(points: Sequence[RunPoint], store: ResultStore, resume: bool) -> list[RunPoint]:
    """The runs still to do: all of them, or with ``resume`` those whose key has no row."""
    if not resume:
        return list(points)
    done = store.done_keys()
    return [p for p in points if p.key not in done]


def run_campaign(
    client: Client,
    fly: FlyFn,
    points: Sequence[RunPoint],
    store: ResultStore,
    *,
    campaign: str,
    timeout_s: float,
    skipped: int = 0,
    progress: Progress | None = None,
) -> CampaignSummary:
    """Submit every point, write each row as its task finishes, return the tally. On an
    interrupt the unfinished tasks are cancelled (their rows are not written) and it re-raises."""
    summary = CampaignSummary(total=len(points) + skipped, skipped=skipped)
    t0 = time.perf_counter()
    futures: dict[Future, RunPoint] = {}
    for p in points:
        fut = client.submit(execute, fly, p.cfg, timeout_s, key=f"run-{campaign}-{p.key}", pure=False)
        futures[fut] = p
    pending = set(futures)
    try:
        while pending:
            try:
                done, pending_ = wait(list(pending), timeout=1.0, return_when="FIRST_COMPLETED")
            except TimeoutError:  # nothing finished within the second: look again
                continue
            pending = set(pending_)
            for fut in done:
                point = futures[fut]
                if fut.status == "finished":
                    res = fut.result()
                else:  # the worker died (KilledWorker), the task was lost or cancelled
                    try:
                        exc = fut.exception()
                        text = f"{type(exc).__name__}: {exc}"
                    except Exception as why:  # e.g. CancelledError
                        text = f"{type(why).__name__}: task {fut.status}"
                    res = {"report": None, "wall_s": float("nan"), "worker": "", "error": text}
                row = make_row(point, campaign, res["report"], wall_s=res["wall_s"], error=res["error"],
                               worker=res["worker"])
                store.write(row)
                summary.done += 1
                summary.failures += bool(row["error"])
                summary.outcomes[row["outcome"]] = summary.outcomes.get(row["outcome"], 0) + 1
                fut.release()
                if progress is not None:
                    progress.update(summary.done, summary.failures)
    except BaseException:
        client.cancel(list(pending))
        raise
    finally:
        summary.wall_s = time.perf_counter() - t0
    return summary
