"""What the flight recorder's durability costs (issue 12 §6): fsync every log_fsync_interval_s.

A flight-like stream in real time (25 fps frames, 100 signal records and 50 MAVLink messages a
second) into a FlightRecorder on the chosen folder's file system, once with the fsync interval of the
configuration and once with fsync only at close; prints medians: the loop's cost of one record (it
never waits for the disk), the duration of one fsync round (all files + the video), the close time,
and the writer thread's CPU time per second of flight.

    python benchmarks/bench_recorder.py [--dir /tmp] [--seconds 10] [--width 320 --height 240]
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from groundstation.config import build_config
from groundstation.logs.recorder import FlightRecorder
from groundstation.ports import RawMessage, VideoFrame


def run(folder: Path, seconds: float, size: tuple[int, int], fsync_interval_s: float) -> dict[str, float]:
    cfg = build_config({})
    fsyncs: list[float] = []
    real_fsync = os.fsync

    def timed(fd: int) -> None:
        t0 = time.perf_counter()
        real_fsync(fd)
        fsyncs.append(time.perf_counter() - t0)

    os.fsync = timed  # type: ignore[assignment]
    try:
        rec = FlightRecorder(folder, cfg, 0.0, fsync_interval_s=fsync_interval_s)
        n_init = len(fsyncs)  # the folder's, at creation
        rng = np.random.default_rng(0)
        base = rng.integers(0, 255, (size[1] + 64, size[0] + 64), dtype=np.uint8)
        put_s: list[float] = []
        raw = bytes(40)
        t_start = time.monotonic()
        cpu0 = time.thread_time()  # the producer's own CPU, subtracted below
        proc0 = time.process_time()
        k = 0
        while (t := time.monotonic() - t_start) < seconds:
            dx = k % 64
            img = np.ascontiguousarray(base[dx:dx + size[1], dx:dx + size[0]])
            t0 = time.perf_counter()
            rec.frame(VideoFrame(seq=k, t_recv_s=t, image=img), t - 0.08)
            for j in range(4):
                rec.event("tick", t, k=k, j=j, values=[float(v) for v in range(20)])
            rec.messages([RawMessage(t_s=t, raw=raw, outgoing=False) for _ in range(2)])
            put_s.append(time.perf_counter() - t0)
            k += 1
            time.sleep(max(0.0, (k / 25.0) - (time.monotonic() - t_start)))
        producer_cpu = time.thread_time() - cpu0
        n_run = len(fsyncs) - n_init
        t0 = time.perf_counter()
        h = rec.close(timeout_s=30.0)
        close_s = time.perf_counter() - t0
        writer_cpu = time.process_time() - proc0 - producer_cpu
    finally:
        os.fsync = real_fsync  # type: ignore[assignment]
    assert h.ok, h.text()
    during = fsyncs[n_init:n_init + n_run]
    rounds = max(n_run // 4, 1)  # a round: the three files and the video
    return {"put_us_p50": statistics.median(put_s) * 1e6,
            "fsync_ms_p50": statistics.median(during) * 1e3 if during else float("nan"),
            "fsync_round_ms": sum(during) * 1e3 / rounds if during else 0.0,
            "fsync_rounds_per_s": rounds / seconds if n_run else 0.0,
            "close_ms": close_s * 1e3, "writer_cpu_ms_per_s": writer_cpu * 1e3 / seconds,
            "mb_per_s": sum(f.stat().st_size for f in folder.iterdir()) / 1e6 / seconds}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dir", type=Path, default=Path(tempfile.gettempdir()))
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--width", type=int, default=320)
    ap.add_argument("--height", type=int, default=240)
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    interval = build_config({}).flight.log_fsync_interval_s
    print(f"{a.width}x{a.height} at 25 fps, {a.seconds:g} s per run, median of {a.repeat} runs, in {a.dir}")
    for label, iv in ((f"fsync every {interval:g} s", interval), ("fsync at close only", 1e9)):
        runs = []
        for _ in range(a.repeat):
            with tempfile.TemporaryDirectory(dir=a.dir) as d:
                runs.append(run(Path(d) / "run", a.seconds, (a.width, a.height), iv))
        med = {k: statistics.median(r[k] for r in runs) for k in runs[0]}
        print(f"{label:<22} record put {med['put_us_p50']:.1f} µs | fsync {med['fsync_ms_p50']:.2f} ms each, "
              f"{med['fsync_round_ms']:.2f} ms a round, {med['fsync_rounds_per_s']:.2f} rounds/s | close "
              f"{med['close_ms']:.1f} ms | writer CPU {med['writer_cpu_ms_per_s']:.1f} ms/s | "
              f"{med['mb_per_s']:.2f} MB/s")


if __name__ == "__main__":
    main()
