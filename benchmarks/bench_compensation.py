"""Latency benchmarks: compensation of the video delay, and the online latency estimate.

    .venv/bin/python benchmarks/bench_compensation.py [--quick]

1. With 100 ms video latency and 15 Hz IMU, the error of the estimator's "now" w (measurements
applied
   at their capture time, propagated to the arrival of the newest frame) against the error of taking
   the newest measurement as current. Target: ratio <= 0.5.
2. The video latency estimated online from the gyro and the rotation seen in the images (the
front-end
   on rendered frames), against the true one; target within 10 ms.
"""

from __future__ import annotations

import argparse

import numpy as np
from vision_harness import NOISELESS, Sensors, fly  # type: ignore[import-not-found]

from groundstation.core.frontend import FlowFrontEnd, FrontEndParams
from groundstation.core.latency import LatencyEstimator, LatencyParams
from tests.vision.scenes import Motion, flat_scene, imu_samples


def compensation(quick: bool) -> None:
    print("\n== Latency compensation: video 100 ms late, IMU/attitude 15 Hz, velocity 10 Hz ==")
    print("flat ground, d about 1.5 m, forward 0.4 m/s, speed and height oscillating at 0.6 Hz;")
    print("RMS of |w - w_true(now)| over the frames, 1/s (and per cent of the mean |w|)")
    print(f"{'sensors':<12} {'image':>8} {'latest meas':>12} {'estimator now':>14} {'ratio':>6}")
    dur = 8.0 if quick else 20.0
    motion = Motion(np.array([0.0, 0.0, -1.5]), np.array([0.4, 0.0, 0.0]),
                    amp_rad=(0.05, 0.05, 0.1), osc_amp_mps=(0.2, 0.0, 0.25), osc_freq_hz=0.6)
    for W, H in ((320, 240), (640, 480)):
        from tests.vision.scenes import paper_camera

        scene = flat_scene(paper_camera(W, H), noise_std=3.0)
        for label, sens in (("noisy", Sensors()), ("noise-free", NOISELESS)):
            recs = fly(scene, motion, dur, latency_s=0.1, sensors=sens, seed=9)
            latest, now, wmag = [], [], []
            last = None
            for r in recs:
                if r.meas is not None:
                    last = r.meas
                if r.t_arrival_s < 2.0 or last is None or r.est_now is None or not r.est_now.valid:
                    continue
                latest.append(np.linalg.norm(last.w_ned - r.w_true_now))
                now.append(np.linalg.norm(r.est_now.w_ned - r.w_true_now))
                wmag.append(np.linalg.norm(r.w_true_now))
            a = float(np.sqrt(np.mean(np.square(latest))))
            b = float(np.sqrt(np.mean(np.square(now))))
            m = float(np.mean(wmag))
            print(f"{label:<12} {W}x{H:<4} {a:7.4f} ({100 * a / m:4.1f}%) {b:8.4f} "
                  f"({100 * b / m:4.1f}%) {b / a:6.2f}")


def online(quick: bool) -> None:
    print("\n== Online latency estimate (gyro vs image rotation, front-end on rendered frames) ==")
    print("attitude excitation about 0.12-0.3 rad at 0.35-0.8 Hz; "
          "IMU gyro 15 Hz (noise 0.005 rad/s)")
    print(f"{'true ms':>8} {'told ms':>8} {'estimate ms':>11} {'sigma ms':>8} {'corr':>5} "
          f"{'pairs':>5} {'confident':>9} {'first confident after s':>23}")
    motion = Motion(np.array([0.0, 0.0, -1.5]), np.array([0.3, 0.0, 0.0]),
                    amp_rad=(0.12, 0.1, 0.3), freq_hz=(0.8, 0.55, 0.35))
    dur = 8.0 if quick else 14.0
    scene = flat_scene(noise_std=2.0)
    for true_lat, told in ((0.08, 0.02), (0.10, 0.08), (0.15, 0.0)):
        rng = np.random.default_rng(int(1000 * true_lat))
        hist = motion.history(-1.0, dur + 1.0)
        fe = FlowFrontEnd(FrontEndParams(), scene.camera)
        est = LatencyEstimator(LatencyParams(window_s=dur))
        imu = imu_samples(motion, 0.0, dur + 1.0, 15.0, rng, gyro_sigma=0.005)
        j = 0
        prev = None
        first = None
        for k, tc in enumerate(np.arange(0.5, dur, 0.04)):
            arrival = tc + true_lat + rng.uniform(-0.003, 0.003)
            while j < len(imu) and imu[j].t_meas_s <= arrival:
                est.add_gyro(imu[j].t_meas_s, imu[j].gyro_frd)
                j += 1
            m = fe.process(scene.render(motion, tc, rng), arrival - told, hist, seq=k)
            if m is not None and prev is not None:
                est.add_image_rate(prev, arrival, m.omega_img_frd)
            prev = arrival
            if first is None and k % 25 == 0 and est.estimate().confident:
                first = arrival
        e = est.estimate()
        print(f"{1000 * true_lat:8.0f} {1000 * told:8.0f} {1000 * e.latency_s:11.1f} "
              f"{1000 * e.sigma_s:8.2f} {e.correlation:5.3f} {e.n_pairs:5d} {str(e.confident):>9} "
              f"{'-' if first is None else f'{first:.1f}':>23}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    compensation(args.quick)
    online(args.quick)


if __name__ == "__main__":
    main()
