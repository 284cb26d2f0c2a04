"""Frame-to-command latency at 320x240 and 640x480, per stage, against bare LK on the same frames.

    .venv/bin/python benchmarks/bench_latency.py [--quick] [--repeats 5] [--no-flight | --flight-only]

Targets (issue "frame-to-command latency p99 <= 8 ms at 640x480"): frame arrival -> the
SET_ATTITUDE_TARGET bytes written, p99 <= 8 ms at 640x480 and <= 1.5x the p99 of a bare
``cv2.calcOpticalFlowPyrLK`` on the same frames (same point count, window, pyramid depth and
termination criteria: the front-end's parameters; bare = no initial flow, no check, no fit).

1. Offline, on rendered frames (the simulator's renderer, the paper's 70° camera, 1 m over textured
   ground at 0.3 m/s with the attitude swinging; JPEG-coded as the simulator streams them, the
   front-end and bare LK on the decoded frames), in this process: per frame the decoding of the
   frame as the simulator streams it (JPEG, its quality, ``cv2.imdecode`` to grey), the front-end's
   ``process()`` with the flight's inputs (attitude history, velocity, course), the estimator's
   ``add_flow`` + ``estimate`` and the bare LK, interleaved frame by frame in a rotating order so
   that a noisy machine slows all alike. Per repeat p50/p99/max; printed: medians over the repeats,
   and the ratios to bare LK. With 1 and 2 OpenCV threads (the CLI sets one).
2. The real flight loop in the real-time simulator (its own process, MAVLink over UDP, MJPEG over
   HTTP), the dashboard open in a headless chromium tab (tests/web/headless.py), following the
   terrain: the flight's per-frame records (``groundstation.flight.timing.FrameLatency``, from
   ``app.latencies()``) collected by :func:`collect_latencies` over ``--window`` seconds, ``--repeats``
   times; p50/p99/max of arrival -> bytes written and of each stage, medians over the windows; then
   bare LK on frames taken from the same stream, and the ratio. Skipped, with the reason, when the
   flight loop does not publish its timing records yet.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from groundstation.core.estimator import TerrainEstimator  # noqa: E402
from groundstation.core.frontend import FlowFrontEnd, FrontEndParams  # noqa: E402
from groundstation.core.window import visible_cap_points  # noqa: E402
from tests.vision.scenes import Motion, flat_scene, paper_camera  # noqa: E402

SIZES = ((320, 240), (640, 480))
TARGET_P99_MS = 8.0
TARGET_RATIO = 1.5
STAGES = ("decode_s", "wait_s", "frontend_s", "estimator_s", "control_s", "encode_s", "write_s")
"""the stages of ``FrameLatency`` printed (``wait_s``: arrival to the loop taking the frame)"""


# --- bare LK with the front-end's parameters ------------------------------------------------------


@dataclass(frozen=True)
class BareLk:
    """``cv2.calcOpticalFlowPyrLK`` on the points of the front-end's window, with its window size,
    pyramid depth and criteria; no initial flow, no check, no fit."""

    points: np.ndarray
    params: FrontEndParams

    @classmethod
    def for_camera(cls, camera: Any, down_frd: np.ndarray,
                   params: FrontEndParams | None = None) -> BareLk:
        p = params or FrontEndParams()
        _, uv, vis = visible_cap_points(p.n_points, p.theta0_rad, down_frd, camera,
                                        margin_px=p.border_px)
        return cls(np.ascontiguousarray(uv[vis], dtype=np.float32), p)

    def __call__(self, prev: np.ndarray, nxt: np.ndarray) -> None:
        p = self.params
        cv2.calcOpticalFlowPyrLK(
            prev, nxt, self.points, None, winSize=(p.lk_win_px, p.lk_win_px),
            maxLevel=p.lk_levels, minEigThreshold=p.lk_min_eig,
            criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, p.lk_iterations,
                      p.lk_epsilon_px))


def percentiles_ms(samples_s: Sequence[float]) -> tuple[float, float, float]:
    a = 1e3 * np.asarray(samples_s, dtype=float)
    return float(np.median(a)), float(np.percentile(a, 99)), float(a.max())


def median_rows(per_repeat: list[dict[str, tuple[float, float, float]]]
                ) -> dict[str, tuple[float, float, float]]:
    """Per key the median over the repeats of p50, p99 and max."""
    return {k: tuple(statistics.median(r[k][i] for r in per_repeat) for i in range(3))  # type: ignore[misc]
            for k in per_repeat[0]}


# --- 1. offline: the same rendered frames ---------------------------------------------------------


@dataclass
class Clip:
    frames: list[np.ndarray]
    jpegs: list[bytes]
    motion: Motion
    camera: Any
    telemetry: list[tuple[float, int, Any]]


def render_clip(width_px: int, height_px: int, n_frames: int, jpeg_quality: int = 90) -> Clip:
    from vision_harness import NOISELESS, telemetry  # type: ignore[import-not-found]

    scene = flat_scene(paper_camera(width_px, height_px), noise_std=2.0, seed=width_px)
    motion = Motion(np.array([0.0, 0.0, -1.0]), np.array([0.3, 0.05, 0.0]),
                    amp_rad=(0.06, 0.05, 0.15), freq_hz=(0.7, 0.5, 0.3))
    rng = np.random.default_rng(1)
    jpegs = []
    for k in range(n_frames):
        ok, buf = cv2.imencode(".jpg", scene.render(motion, k / 25.0, rng),
                               [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality])
        assert ok
        jpegs.append(buf.tobytes())
    # what the flight sees: the frames as they come out of the stream
    frames = [cv2.imdecode(np.frombuffer(j, np.uint8), cv2.IMREAD_GRAYSCALE) for j in jpegs]
    tel = sorted(telemetry(motion, -1.0, n_frames / 25.0 + 1.0, NOISELESS,
                           np.random.default_rng(0)), key=lambda e: e[0])
    return Clip(frames, jpegs, motion, scene.camera, tel)


class _OfflineRun:
    """One pass over a clip: the stages of each frame as separate calls, each timing itself."""

    def __init__(self, clip: Clip, latency_s: float = 0.08) -> None:
        self.clip = clip
        self.latency_s = latency_s
        self.fe = FlowFrontEnd(FrontEndParams(), clip.camera)
        self.est = TerrainEstimator()
        self.bare = BareLk.for_camera(clip.camera,
                                      clip.motion.R(0.0).T @ np.array([0.0, 0.0, 1.0]))
        self.course = np.array([1.0, 0.0, 0.0])
        self._j = 0

    def telemetry_until(self, t_s: float) -> None:
        feed = (self.est.add_attitude, self.est.add_imu, self.est.add_velocity)
        tel = self.clip.telemetry
        while self._j < len(tel) and tel[self._j][0] <= t_s:
            feed[tel[self._j][1]](tel[self._j][2])
            self._j += 1

    def decode(self, k: int) -> dict[str, float]:
        t0 = time.perf_counter()
        cv2.imdecode(np.frombuffer(self.clip.jpegs[k], np.uint8), cv2.IMREAD_GRAYSCALE)
        return {"decode": time.perf_counter() - t0}

    def vision(self, k: int) -> dict[str, float]:
        """The front-end with the flight's inputs, then the estimator (as the flight does)."""
        tc = k / 25.0
        est = self.est
        t0 = time.perf_counter()
        s = est.state_at(tc)
        v = None if s is None else s.x[1:4].copy()
        m = self.fe.process(self.clip.frames[k], tc, est.history, v_ned=v,
                            course_ned=self.course, seq=k)
        t1 = time.perf_counter()
        if m is not None:
            est.add_flow(m)
        est.estimate(tc + self.latency_s, heading_ned=self.course)
        return {"frontend": t1 - t0, "estimator": time.perf_counter() - t1}

    def lk(self, k: int) -> dict[str, float]:
        t0 = time.perf_counter()
        self.bare(self.clip.frames[k - 1], self.clip.frames[k])
        return {"bare_lk": time.perf_counter() - t0}


def offline_repeat(clip: Clip, skip: int = 3) -> dict[str, list[float]]:
    """Per-frame durations (s) of each stage over the clip, the stages interleaved frame by frame
    in a rotating order."""
    run = _OfflineRun(clip)
    out: dict[str, list[float]] = {"decode": [], "frontend": [], "estimator": [], "bare_lk": []}
    for k in range(len(clip.frames)):
        run.telemetry_until(k / 25.0 + run.latency_s)
        steps: list[Callable[[int], dict[str, float]]] = [run.decode, run.vision]
        if k:
            steps.append(run.lk)
        r = k % len(steps)
        for step in steps[r:] + steps[:r]:
            t = step(k)
            if k >= skip:
                for name, dt in t.items():
                    out[name].append(dt)
    return out


def offline(sizes: Sequence[tuple[int, int]], n_frames: int, repeats: int,
            threads: Sequence[int]) -> dict[tuple[int, int, int], dict[str, tuple[float, float, float]]]:
    results = {}
    for W, H in sizes:
        clip = render_clip(W, H, n_frames)
        for nt in threads:
            cv2.setNumThreads(nt)
            reps = [{k: percentiles_ms(v) for k, v in offline_repeat(clip).items()}
                    for _ in range(repeats)]
            med = median_rows(reps)
            results[(W, H, nt)] = med
            _print_offline(W, H, nt, repeats, n_frames, med)
    return results


def _print_offline(W: int, H: int, nt: int, repeats: int, n: int,
                   med: dict[str, tuple[float, float, float]]) -> None:
    print(f"\n== offline {W}x{H}, {nt} OpenCV thread(s): medians over {repeats} repeats of "
          f"{n - 3} frames, ms ==")
    print(f"{'stage':<28}{'p50':>8}{'p99':>8}{'max':>8}")
    names = {"decode": "decode (JPEG -> grey)", "frontend": "front-end process()",
             "estimator": "estimator add + estimate", "bare_lk": "bare calcOpticalFlowPyrLK"}
    for k, label in names.items():
        print(f"{label:<28}" + "".join(f"{x:8.2f}" for x in med[k]))
    tot = [med["decode"][i] + med["frontend"][i] + med["estimator"][i] for i in range(2)]
    b = med["bare_lk"]
    print(f"{'decode + FE + estimator':<28}{tot[0]:8.2f}{tot[1]:8.2f}   (sum of the stage "
          "percentiles: an upper bound)")
    print(f"front-end / bare LK: p50 {med['frontend'][0] / b[0]:.2f}, p99 "
          f"{med['frontend'][1] / b[1]:.2f} (target <= {TARGET_RATIO}); decode + FE + estimator "
          f"/ bare LK p99 {tot[1] / b[1]:.2f}")


# --- 2. the real flight -----------------------------------------------------------------------------


def collect_latencies(app: Any, window_s: float) -> list[Any]:
    """The flight's per-frame timing records (``FrameLatency``) of frames that arrived during the
    next ``window_s`` seconds (``app.latencies()`` holds the most recent few thousand)."""
    before = app.latencies()
    t_last = before[-1].t_arrival_s if before else float("-inf")
    time.sleep(window_s)
    return [r for r in app.latencies() if r.t_arrival_s > t_last]


def summarize(records: Sequence[Any]) -> dict[str, tuple[float, float, float]]:
    """p50/p99/max (ms) of arrival -> written and of each stage."""
    out = {"total_s": percentiles_ms([r.total_s for r in records])}
    for s in STAGES:
        if hasattr(records[0], s):
            out[s] = percentiles_ms([getattr(r, s) for r in records])
    return out


def grab_frames(url: str, n: int, timeout_s: float = 20.0) -> list[np.ndarray]:
    """``n`` consecutive grey frames of the simulator's MJPEG stream."""
    from drivers.video.mjpeg_http import open_mjpeg

    class _Clock:
        def now(self) -> float:
            return time.monotonic()

        def sleep(self, dt_s: float) -> None:
            time.sleep(dt_s)

    reader = open_mjpeg(url, _Clock(), grey=True, open_timeout_s=5.0, read_timeout_s=5.0)
    if reader is None:
        raise RuntimeError(f"{url} is not an MJPEG stream")
    out: list[np.ndarray] = []
    t_end = time.monotonic() + timeout_s
    try:
        while len(out) < n and time.monotonic() < t_end:
            part = reader.read()
            if part.image is not None:
                out.append(part.image)
    finally:
        reader.close()
    return out


def flight(sizes: Sequence[tuple[int, int]], window_s: float, repeats: int) -> None:
    try:
        from groundstation.flight.timing import FrameLatency
    except ImportError as exc:
        print(f"\n== flight: skipped: the flight loop does not publish its timing records yet "
              f"({exc}) ==")
        return
    missing = {f.name for f in fields(FrameLatency)} - {"t_arrival_s", "total_s", *STAGES}
    if missing:
        print(f"note: FrameLatency has fields this benchmark does not print: {sorted(missing)}")
    from bench_dashboard import fly  # type: ignore[import-not-found]

    from groundstation.config import load_scenario
    from tests.web.headless import Browser, browser_cpus, chromium_missing, open_sim_flight
    from web import start_dashboard

    why = chromium_missing()
    if why:
        print(f"\n== flight: skipped: {why} ==")
        return
    for W, H in sizes:
        cfg = load_scenario("paper-experiment", ["flight.follow_time_s=3600",
                                                 f"camera.width_px={W}", f"camera.height_px={H}"])
        sim_flight = open_sim_flight(cfg)
        browser = Browser(cpus=browser_cpus())
        dash = None
        try:
            app = sim_flight.app
            fly(app, cfg)
            dash = start_dashboard(app, cfg.web, port=0)
            browser.page(dash.url)
            time.sleep(2.0)
            per_window = []
            for r in range(repeats):
                fly(app, cfg)
                recs = collect_latencies(app, window_s)
                if not recs:
                    raise SystemExit("no timing records: is the flight loop publishing them?")
                per_window.append(summarize(recs))
                s = per_window[-1]["total_s"]
                state = getattr(getattr(app, "fsm", None), "state", None)
                print(f"  [{W}x{H} {r + 1}] {len(recs)} frames ({len(recs) / window_s:.1f} Hz) "
                      f"commanded: arrival -> written p50 {s[0]:.2f} p99 {s[1]:.2f} max "
                      f"{s[2]:.2f} ms; state at the end {getattr(state, 'value', state)}",
                      flush=True)
            url = getattr(sim_flight.sim, "video_source", None)
            frames = (grab_frames(url, 60) if isinstance(url, str) and url.startswith("http")
                      else render_clip(W, H, 60).frames)
        finally:
            if dash is not None:
                dash.stop()
            browser.close()
            sim_flight.stop()
        bare = BareLk.for_camera(cfg.camera.model_at(W, H), np.array([0.0, 0.0, 1.0]))
        bare_reps = []
        for _ in range(repeats):
            ts = []
            for a, b in zip(frames, frames[1:], strict=False):
                t0 = time.perf_counter()
                bare(a, b)
                ts.append(time.perf_counter() - t0)
            bare_reps.append({"bare_lk": percentiles_ms(ts)})
        _print_flight(W, H, window_s, median_rows(per_window), median_rows(bare_reps)["bare_lk"])


def _print_flight(W: int, H: int, window_s: float, med: dict[str, tuple[float, float, float]],
                  bare: tuple[float, float, float]) -> None:
    print(f"\n== flight {W}x{H}: real-time simulator, dashboard open in headless chromium; "
          f"medians over windows of {window_s:g} s, ms ==")
    print(f"{'stage':<34}{'p50':>8}{'p99':>8}{'max':>8}")
    labels = {"total_s": "arrival -> SET_ATTITUDE_TARGET written", "decode_s": "  decode",
              "wait_s": "  wait for the loop", "frontend_s": "  front-end",
              "estimator_s": "  estimator", "control_s": "  control", "encode_s": "  encode",
              "write_s": "  send (write)"}
    for k, label in labels.items():
        if k in med:
            print(f"{label:<34}" + "".join(f"{x:8.2f}" for x in med[k]))
    print(f"{'bare LK on frames of the stream':<34}" + "".join(f"{x:8.2f}" for x in bare))
    p99 = med["total_s"][1]
    print(f"p99 {p99:.2f} ms (target <= {TARGET_P99_MS:g} at 640x480); ratio to bare LK p99 "
          f"{p99 / bare[1]:.2f} (target <= {TARGET_RATIO})")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer frames and repeats")
    ap.add_argument("--repeats", type=int, default=None)
    ap.add_argument("--frames", type=int, default=None, help="frames per offline repeat")
    ap.add_argument("--window", type=float, default=10.0, help="seconds per flight window")
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2],
                    help="OpenCV thread counts for the offline part")
    ap.add_argument("--no-flight", action="store_true", help="the offline part only")
    ap.add_argument("--flight-only", action="store_true", help="the flight part only")
    args = ap.parse_args()
    repeats = args.repeats or (3 if args.quick else 5)
    n = args.frames or (40 if args.quick else 80)
    if not args.flight_only:
        offline(SIZES, n, repeats, args.threads)
    if not args.no_flight:
        flight(SIZES, args.window, repeats)
    return 0


if __name__ == "__main__":
    sys.exit(main())
