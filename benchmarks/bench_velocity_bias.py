"""What the position can teach about the velocity's bias (issue 13 §3): the best any causal
estimator can do with the simulator's sensor model, against the project's filter on the same
streams.

    .venv/bin/python benchmarks/bench_velocity_bias.py [--scenario paper-experiment] [--seeds 100]

Law (11) holds d = v/ω*, so the error of the de-biased speed is the height's error. The velocity
source reads ``u = (1 + scale) v + b + n`` (b: a Gauss-Markov bias, n: white noise per sample), the
position ``z = p + e + m`` (e: a Gauss-Markov drift, m: white noise), both at the link's
LOCAL_POSITION_NED rate, with the values of ``sim.sensors`` in the scenario. The flow says nothing
about v alone (it measures v/d), so the position is all there is to learn b from.

1. **Bound**: the Kalman filter with the TRUE model (state p, b, e; u as the input) is the best
   causal linear estimator of b; its std of b, as a per cent of the scenario's v*, is the floor of
   the instantaneous error of any estimator on these sensors: in steady state for the
   Gauss-Markov bias, at the start of the window for a constant one (a scale error at a constant
   speed, its prior the scale's size).
2. **The project's filter** (``groundstation.core.velocity_bias``, the scenario's
   ``estimator.velocity_bias_*`` parameters) on the same streams, seeded: the error of the mean
   de-biased speed over the window in which ``bench_controllers.py`` takes its steady error (the
   last 10 s of the follow), per cent of v*: RMS over the seeds, p90, max, and the median over groups
   of ten seeds of the worst of each group (issue 13's target is the worst of seeds 1-10).

Pure numpy on the core's filter: no flight, a few seconds per hundred seeds.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy.linalg import expm

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from groundstation.config import load_scenario  # noqa: E402
from groundstation.core import velocity_bias as vb  # noqa: E402


def gm_path(rng: np.random.Generator, n: int, dt: float, sigma: float, tau: float) -> np.ndarray:
    """(n, 3) first-order Gauss-Markov samples, stationary std ``sigma``, time constant ``tau``."""
    a = np.exp(-dt / tau)
    q = sigma * np.sqrt(1.0 - a * a)
    x = np.zeros((n, 3))
    x[0] = sigma * rng.standard_normal(3)
    for k in range(1, n):
        x[k] = a * x[k - 1] + q * rng.standard_normal(3)
    return x


def bound_sigma_b(rate_hz: float, s, seconds: float, constant_prior_mps: float = 0.0) -> float:
    """Std (m/s) of b after ``seconds`` from the Kalman filter with the true model, one axis: b
    Gauss-Markov as configured, or (``constant_prior_mps`` > 0, no Gauss-Markov part) an unknown
    constant with that prior std (a scale error at a constant speed)."""
    dt = 1.0 / rate_hz
    constant = constant_prior_mps > 0.0
    inv_tb = 0.0 if constant else 1.0 / max(s.velocity_bias_tau_s, 1e-6)
    qb = 0.0 if constant else 2.0 * s.velocity_bias_mps**2 * inv_tb
    td = max(s.position_drift_tau_s, 1e-6)
    A = np.array([[0.0, -1.0, 0.0], [0.0, -inv_tb, 0.0], [0.0, 0.0, -1.0 / td]])
    Qc = np.diag([s.velocity_noise_mps**2 * dt, qb, 2.0 * s.position_drift_m**2 / td])
    M = np.zeros((6, 6))
    M[:3, :3], M[:3, 3:], M[3:, 3:] = -A, Qc, A.T
    E = expm(M * dt)  # Van Loan: the exact discrete F and Q
    F = E[3:, 3:].T
    Q = F @ E[:3, 3:]
    H = np.array([[1.0, 0.0, 1.0]])
    R = max(s.position_noise_m, 1e-6) ** 2
    sb0 = constant_prior_mps if constant else max(s.velocity_bias_mps, 1e-6)
    P = np.diag([R, sb0**2, max(s.position_drift_m, 1e-6) ** 2])
    for _ in range(int(seconds * rate_hz)):
        P = F @ P @ F.T + Q
        S = H @ P @ H.T + R
        K = P @ H.T / S
        P = (np.eye(3) - K @ H) @ P
    return float(np.sqrt(P[1, 1]))


def window_error(seed: int, s, params: vb.BiasParams, v_mps: float, rate_hz: float,
                 window_s: tuple[float, float]) -> float:
    """The project's filter on one seeded stream: mean over the window of (de-biased speed - true
    speed) / true speed, along the course."""
    rng = np.random.default_rng(seed)
    dt = 1.0 / rate_hz
    n = int(window_s[1] * rate_hz) + 1
    t = np.arange(n) * dt
    v = np.array([v_mps, 0.0, 0.0])
    b = gm_path(rng, n, dt, s.velocity_bias_mps, s.velocity_bias_tau_s)
    e = gm_path(rng, n, dt, s.position_drift_m, s.position_drift_tau_s)
    u = v * (1.0 + s.velocity_scale_error) + b + s.velocity_noise_mps * rng.standard_normal((n, 3))
    z = t[:, None] * v + e + s.position_noise_m * rng.standard_normal((n, 3))
    st = vb.start(0.0, z[0], u[0], 0.0, params)
    err = []
    for k in range(1, n):
        st = vb.on_velocity(st, t[k], u[k], params)
        st = vb.on_position(st, t[k], z[k], params)
        if t[k] >= window_s[0]:
            # the de-biased speed u - b̂ against the truth, without the white noise of u (the
            # loop's speed filter averages it away over the window)
            err.append((v[0] * (1.0 + s.velocity_scale_error) + b[k, 0] - st.x[3]) - v[0])
    return float(np.mean(err)) / v_mps


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="paper-experiment")
    ap.add_argument("--seeds", type=int, default=100, help="seeds per case (a multiple of 10)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a configuration override (e.g. estimator.velocity_bias_walk_mps_rthz=0.005)")
    args = ap.parse_args()
    cfg = load_scenario(args.scenario, args.set)
    rate = cfg.link.local_position_rate_hz
    v = abs(cfg.control.v_star_mps)
    t_end = cfg.flight.follow_time_s + 10.0  # take-off and hover before the follow, about
    window = (t_end - 10.0, t_end)
    params = cfg.estimator.params().bias
    base = cfg.sim.sensors
    cases = {
        "gm (the simulator's default)": base,
        "scale -5 % (ArduPilot's EKF)": replace(base, velocity_bias_mps=0.0,
                                                velocity_scale_error=-0.05),
    }
    seeds = max(10, args.seeds - args.seeds % 10)
    print(f"{args.scenario}: v* {v:.2f} m/s, positions at {rate:g} Hz, steady window "
          f"{window[0]:.0f}-{window[1]:.0f} s after the filter starts, {seeds} seeds per case")
    print(f"{'case':<30}{'bound sigma_b':>14}{'rms':>8}{'p90':>8}{'max':>8}{'worst of 10':>13}")
    for name, s in cases.items():
        if s.velocity_bias_mps > 0:
            sb = bound_sigma_b(rate, s, 120.0)  # steady state
        else:  # an unknown constant: what is left of it when the window starts
            sb = bound_sigma_b(rate, s, window[0], abs(s.velocity_scale_error) * v)
        e = np.array([window_error(k, s, params, v, rate, window) for k in range(1, seeds + 1)])
        a = np.abs(e)
        worst10 = float(np.median(a.reshape(-1, 10).max(axis=1)))
        print(f"{name:<30}{sb / v:>13.2%} {np.sqrt(np.mean(e**2)):>7.2%} "
              f"{np.percentile(a, 90):>7.2%} {a.max():>7.2%} {worst10:>12.2%}", flush=True)
    print("bound: the std of the best causal estimator of b (true model) as a per cent of v*; the "
          "other columns: the project's filter, error of the window's mean speed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
