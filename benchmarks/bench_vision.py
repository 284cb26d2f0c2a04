"""Vision benchmarks: flow accuracy against truth, fast rotation, slope, and cost per frame.

    .venv/bin/python benchmarks/bench_vision.py [--quick] [--section accuracy|rotation|slope|cost|
        derotation_cost] [--set fuse_attitude=true ...]

Renders the simulator's textured terrain (drivers.sim.render) with sensor noise, runs the flow
front-end and the terrain estimator as the flight does (video latency 80 ms, IMU and attitude 15 Hz,
velocity 10 Hz), and prints tables of the measured numbers. Targets (issue 5): w_x, w_z median error
<= 1 %, p95 <= 2.5 %; <= 1 % during 200 °/s rotation; slope error <= 0.5° median on the 14° ramp at
omega* = 0.1 1/s; front-end + estimator <= 1.15x the bare calcOpticalFlowPyrLK call per frame.
Issue 13 §2: median <= 1 %, p95 <= 2.5 % in every noisy row, swings included, at <= 1.25x the
per-frame cost of the Hermite de-rotation (``derotation_cost``). ``--set`` overrides front-end
parameters in the accuracy and rotation sections (``--set fuse_attitude=true``: the fused
attitude fit; off by default, the Hermite curve).
"""

from __future__ import annotations

import argparse
import time

import cv2
import numpy as np
from vision_harness import NOISELESS, Sensors, fly  # type: ignore[import-not-found]

from groundstation.core.estimator import TerrainEstimator
from groundstation.core.frontend import FlowFrontEnd, FrontEndParams
from groundstation.core.slope import slope_n_windows
from groundstation.core.window import visible_cap_points
from tests.vision.scenes import Motion, flat_scene, paper_camera, ramp_scene

TH0 = np.radians(20.0)
_SET: dict[str, object] = {}
"""front-end parameters from --set"""


def _params(**kw: object) -> FrontEndParams:
    return FrontEndParams(**{**kw, **_SET})  # type: ignore[arg-type]


def _course_errors(recs, skip=3):
    """Relative errors of the measured w (along the course x, lateral y, vertical z) and of the
    estimator's "now" estimate, against |w|."""
    meas, now = [], []
    for r in recs[skip:]:
        if r.meas is None:
            continue
        wt = r.w_true_meas
        v = wt[:2] / max(np.linalg.norm(wt[:2]), 1e-12)
        Rc = np.array([[v[0], v[1], 0.0], [-v[1], v[0], 0.0], [0.0, 0.0, 1.0]])  # NED -> course
        meas.append(Rc @ (r.meas.w_ned - wt) / np.linalg.norm(wt))
        if r.est_now is not None and r.est_now.valid:
            wn = r.w_true_now
            now.append(Rc @ (r.est_now.w_ned - wn) / np.linalg.norm(wn))
    return np.abs(np.array(meas)), np.abs(np.array(now))


def accuracy(quick: bool) -> None:
    print("\n== Flow accuracy against truth (flat ground, sensor noise) ==")
    print("image noise 3 grey levels; gyro 0.003 rad/s; attitude random walk 1e-4 rad/sqrt(s);")
    print("velocity 0.05 m/s; video latency 80 ms; IMU/attitude 15 Hz. |error| / |w| in per cent:")
    print("measured w (front-end, at its capture time) and the estimator's w at 'now' (arrival).")
    print("'ideal' rows: exact attitude and rates, no IMU/velocity noise (the vision's own error)")
    hdr = (f"{'sensors':>7} {'image':>8} {'d m':>4} {'v m/s':>5} {'frames':>6} | "
           f"{'meas wx med':>11} {'p95':>5} {'wz med':>6} {'p95':>5} | "
           f"{'now wx med':>10} {'p95':>5} {'wz med':>6} {'p95':>5}")
    print(hdr)
    n = 60 if quick else 150
    for label, sens in (("noisy", Sensors()), ("ideal", NOISELESS)):
        for W, H in ((320, 240), (640, 480)):
            scene = flat_scene(paper_camera(W, H), noise_std=3.0, seed=W)
            for d, v in ((1.0, 0.3), (1.0, 0.5), (5.0, 0.3), (5.0, 0.5)):
                _accuracy_row(label, sens, scene, W, H, d, v, n)


def _accuracy_row(label: str, sens: Sensors, scene, W: int, H: int, d: float, v: float,
                  n: int) -> None:
    motion = Motion(np.array([0.0, 0.0, -d]), v * np.array([np.cos(0.5), np.sin(0.5), 0.0]),
                    amp_rad=(0.06, 0.05, 0.15), freq_hz=(0.7, 0.5, 0.3))
    recs = fly(scene, motion, n / 25.0, sensors=sens, params=_params(), seed=int(10 * d + 100 * v))
    m, e = _course_errors(recs)
    cells = [np.median(m[:, 0]), np.percentile(m[:, 0], 95), np.median(m[:, 2]),
             np.percentile(m[:, 2], 95)]
    cells_now = [np.median(e[:, 0]), np.percentile(e[:, 0], 95), np.median(e[:, 2]),
                 np.percentile(e[:, 2], 95)]
    a = " ".join(f"{100 * c:{w}.2f}" for c, w in zip(cells, (11, 5, 6, 5), strict=True))
    b = " ".join(f"{100 * c:{w}.2f}" for c, w in zip(cells_now, (10, 5, 6, 5), strict=True))
    print(f"{label:>7} {W}x{H:<4} {d:4.0f} {v:5.1f} {len(m):6d} | {a} | {b}")


def rotation(quick: bool) -> None:
    print("\n== Fast rotation (d = 1 m, v = 0.3 m/s, 320x240, image noise 3) ==")
    print("|error of measured w| / |w|, per cent; 'plain LK' = no gyro-predicted start, no check")
    print(f"{'case':<44} {'median':>7} {'p95':>7} {'max':>7} {'lost':>5}")
    n = 40 if quick else 100
    scene = flat_scene(noise_std=3.0)
    rate = np.radians(200.0)
    A = 0.25
    cases = [
        ("yaw spin 120 deg/s", Motion(np.array([0, 0, -1.0]), np.array([0.3, 0, 0]),
                                      yaw_rate_rad_s=np.radians(120.0)), 15.0),
        ("yaw spin 200 deg/s", Motion(np.array([0, 0, -1.0]), np.array([0.3, 0, 0]),
                                      yaw_rate_rad_s=rate), 15.0),
        ("roll/pitch swing, peak 200 deg/s, att. 15 Hz",
         Motion(np.array([0, 0, -1.0]), np.array([0.3, 0, 0]), amp_rad=(A, 0.5 * A, 0.0),
                freq_hz=(rate / (2 * np.pi * A), 0.9 * rate / (2 * np.pi * A), 0.1)), 15.0),
        ("roll/pitch swing, peak 200 deg/s, att. 50 Hz",
         Motion(np.array([0, 0, -1.0]), np.array([0.3, 0, 0]), amp_rad=(A, 0.5 * A, 0.0),
                freq_hz=(rate / (2 * np.pi * A), 0.9 * rate / (2 * np.pi * A), 0.1)), 50.0),
    ]
    plain = _params(predict_rotation=False, predict_translation=False, adaptive_levels=False,
                    fb_check=False)
    for name, motion, att_hz in cases:
        for label, params in (("", _params()), (" plain LK", plain)):
            if att_hz != 15.0 and label:
                continue
            recs = fly(scene, motion, n / 25.0, sensors=Sensors(imu_hz=att_hz), params=params,
                       seed=3)
            errs = [np.linalg.norm(r.meas.w_ned - r.w_true_meas) / np.linalg.norm(r.w_true_meas)
                    for r in recs[1:] if r.meas is not None]
            lost = sum(r.meas is None for r in recs[1:])
            e = 100 * np.array(errs) if errs else np.array([np.nan])
            print(f"{name + label:<44} {np.median(e):7.2f} {np.percentile(e, 95):7.2f} "
                  f"{np.max(e):7.2f} {lost:5d}")


def slope(quick: bool) -> None:
    print("\n== Slope on the 14 deg ramp, d* = 5 m, |v*| = 0.5 m/s (omega* = 0.1 1/s) ==")
    print("after 5 s; image noise 3, sensor noise as above; windows: main + one tilted 15 deg back")
    print(f"{'estimator':<58} {'median':>7} {'p95':>7} (deg)")
    dur = 14.0 if quick else 30.0
    alpha = np.radians(14.0)
    scene = ramp_scene(14.0, noise_std=3.0, flat_before_m=-1.0)
    # parallel to the ramp, 5 m from it, going up the slope
    p0 = np.array([0.0, 0.0, -5.0 / np.cos(alpha)])
    motion = Motion(p0, 0.5 * np.array([np.cos(alpha), 0.0, -np.sin(alpha)]),
                    amp_rad=(0.03, 0.03, 0.05), freq_hz=(0.4, 0.3, 0.2))
    params = FrontEndParams(extra_zenith_rad=(np.radians(-15.0),))
    for label, on_normal in (("dynamic estimator, windows vertical (R_t = I)", False),
                             ("dynamic estimator, windows on the estimated normal", True)):
        recs = fly(scene, motion, dur, params=params, window_on_normal=on_normal, seed=5)
        err, err_static = [], []
        for r in recs:
            if r.t_arrival_s < 5.0 or r.est_now is None or not r.est_now.valid:
                continue
            err.append(abs(np.degrees(r.est_now.slope_rad) - 14.0))
            m = r.meas
            if m is not None and len(m.windows) == 2 and not on_normal:
                wts = [w.R_ned_win.T @ w.w_ned for w in m.windows]
                fit = slope_n_windows(wts, [w.R_ned_win for w in m.windows], TH0)
                err_static.append(abs(np.degrees(fit.alpha_rad) - 14.0))
        print(f"{label:<58} {np.median(err):7.2f} {np.percentile(err, 95):7.2f}")
        if err_static:
            print(f"{'  the same frames, static 2-window LS (paper V-B, per frame)':<58} "
                  f"{np.median(err_static):7.2f} {np.percentile(err_static, 95):7.2f}")


def _cost_frames(W: int, H: int, height_m: float, n: int = 40):
    """The cost sections' frames: the noisy flat scene seen from ``height_m`` at 0.3 m/s with a
    small attitude swing, ``n`` frames at 25 Hz (scene, motion, images)."""
    scene = flat_scene(paper_camera(W, H), noise_std=3.0)
    motion = Motion(np.array([0.0, 0.0, -height_m]), np.array([0.3, 0.2, 0.0]),
                    amp_rad=(0.06, 0.05, 0.15))
    return scene, motion, [scene.render(motion, k / 25.0) for k in range(n)]


def cost(quick: bool) -> None:
    cv2.setNumThreads(1)
    print("\n== Cost per frame, one OpenCV thread, medians of interleaved runs (ms) ==")
    print("bare = cv2.calcOpticalFlowPyrLK(prev, next, the 384 window points, 21x21, 3 levels)")
    print(f"{'image':>8} {'bare LK':>8} {'front-end':>9} {'+estimator':>10} {'ratio':>6} "
          f"{'ratio FE only':>13} {'levels':>6}")
    reps = 2 if quick else 5
    for W, H in ((320, 240), (640, 480)):
        scene, motion, imgs = _cost_frames(W, H, height_m=1.5)
        n = len(imgs)
        hist = motion.history(-1.0, n / 25.0 + 1.0)
        down_b = motion.R(0).T @ np.array([0, 0, 1.0])
        _, uv, vis = visible_cap_points(384, TH0, down_b, scene.camera)
        pts = uv[vis].astype(np.float32)
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 0.01)
        from vision_harness import telemetry  # type: ignore[import-not-found]

        tel = sorted(telemetry(motion, -1.0, n / 25.0 + 1.0, NOISELESS, np.random.default_rng(0)),
                     key=lambda e: e[0])
        t_bare, t_fe, t_all = [], [], []
        levels = []
        for _ in range(reps):
            fe = FlowFrontEnd(FrontEndParams(), scene.camera)
            fe2 = FlowFrontEnd(FrontEndParams(), scene.camera)
            est = TerrainEstimator()
            j = 0
            for k in range(n):
                tc = k / 25.0
                # telemetry up to the frame's arrival (80 ms after capture)
                while j < len(tel) and tel[j][0] <= tc + 0.08:
                    (est.add_attitude, est.add_imu, est.add_velocity)[tel[j][1]](tel[j][2])
                    j += 1
                t = time.perf_counter()
                if k:
                    cv2.calcOpticalFlowPyrLK(imgs[k - 1], imgs[k], pts, None, winSize=(21, 21),
                                             maxLevel=3, criteria=crit)
                t1 = time.perf_counter()
                fe2.process(imgs[k], tc, hist)
                t2 = time.perf_counter()
                m = fe.process(imgs[k], tc, est.history)
                if m is not None:
                    est.add_flow(m)
                    est.estimate(tc + 0.08)
                t3 = time.perf_counter()
                if k > 2:
                    t_bare.append(t1 - t)
                    t_fe.append(t2 - t1)
                    t_all.append(t3 - t2)
                    levels.append(fe.stats.last_levels)
        b, f, a = (1e3 * float(np.median(x)) for x in (t_bare, t_fe, t_all))
        print(f"{W}x{H:<4} {b:8.2f} {f:9.2f} {a:10.2f} {a / b:6.2f} {f / b:13.2f} "
              f"{np.median(levels):6.0f}")


def derotation_cost(quick: bool) -> None:
    """Per-frame time of the front-end with the Hermite de-rotation, the fused attitude fit and
    the fit plus the image refinement, on the same frames and the same noisy history (issue 13)."""
    cv2.setNumThreads(1)
    print("\n== De-rotation cost per frame, one OpenCV thread, medians of interleaved runs (ms) ==")
    print("hermite = fuse_attitude off (the default); fused = fuse_attitude on; + refine = "
          "refine_rotation on")
    print(f"{'image':>8} {'hermite':>8} {'fused':>8} {'+refine':>8} {'fused/hermite':>13} "
          f"{'+refine/hermite':>15}")
    from vision_harness import Sensors, telemetry  # type: ignore[import-not-found]

    variants = (FrontEndParams(fuse_attitude=False), FrontEndParams(fuse_attitude=True),
                FrontEndParams(fuse_attitude=True, refine_rotation=True))
    reps = 2 if quick else 5
    for W, H in ((320, 240), (640, 480)):
        scene, motion, imgs = _cost_frames(W, H, height_m=5.0)
        n = len(imgs)
        tel = sorted(telemetry(motion, -1.0, n / 25.0 + 1.0, Sensors(), np.random.default_rng(0)),
                     key=lambda e: e[0])
        times: list[list[float]] = [[] for _ in variants]
        for _ in range(reps):
            fes = [FlowFrontEnd(p, scene.camera) for p in variants]
            est = TerrainEstimator()
            j = 0
            for k in range(n):
                tc = k / 25.0
                while j < len(tel) and tel[j][0] <= tc + 0.08:
                    (est.add_attitude, est.add_imu, est.add_velocity)[tel[j][1]](tel[j][2])
                    j += 1
                order = [(k + i) % len(fes) for i in range(len(fes))]  # interleaved
                for i in order:
                    t = time.perf_counter()
                    fes[i].process(imgs[k], tc, est.history)
                    if k > 2:
                        times[i].append(time.perf_counter() - t)
        h, f, r = (1e3 * float(np.median(x)) for x in times)
        print(f"{W}x{H:<4} {h:8.2f} {f:8.2f} {r:8.2f} {f / h:13.2f} {r / h:15.2f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer frames")
    ap.add_argument("--section", choices=["accuracy", "rotation", "slope", "cost",
                                          "derotation_cost"], action="append")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a front-end parameter for the accuracy and rotation sections")
    args = ap.parse_args()
    for kv in args.set:
        key, _, val = kv.partition("=")
        default = getattr(FrontEndParams(), key)
        _SET[key] = (val.lower() in ("1", "true", "yes")) if isinstance(default, bool) else (
            type(default)(val))
    sections = args.section or ["accuracy", "rotation", "slope", "cost", "derotation_cost"]
    for s in sections:
        globals()[s](args.quick)


if __name__ == "__main__":
    main()
