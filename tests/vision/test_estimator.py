"""Terrain estimator: delayed-measurement equivalence, consistency (NEES/NIS) and behaviour."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

from groundstation.core.estimator import TerrainEstimator
from groundstation.core.frames import GRAVITY_MPS2, quat_to_rot
from groundstation.core.terrain_filter import (
    FilterParams,
    apply_imu,
    initial_state,
    propagate,
    set_attitude,
    update_flow,
    update_velocity,
)
from tests.vision.synth import Dataset, flow_measurement, simulate, window_gain_ned

PARAMS = FilterParams()


def _samples(ds: Dataset) -> list[tuple[float, int, object]]:
    """All samples with their true time, in true time order (inputs before measurements)."""
    ev = ([(a.t_meas_s, 0, a) for a in ds.attitude] + [(m.t_meas_s, 1, m) for m in ds.imu]
          + [(v.t_meas_s, 2, v) for v in ds.velocity] + [(f.t_meas_s, 3, f) for f in ds.flow])
    return sorted(ev, key=lambda e: (e[0], e[1]))


def plain_filter(samples, params: FilterParams, t0_s: float, t_end_s: float):
    """The filter without history: the pure functions called on the samples in the given order."""
    s = initial_state(t0_s, params)
    for _, kind, x in samples:
        if kind == 0:
            s = set_attitude(s, x.t_meas_s, quat_to_rot(x.q_ned_frd), x.omega_frd)
        elif kind == 1:
            s = apply_imu(s, x.t_meas_s, x.accel_frd, params)
        elif kind == 2:
            s, _ = update_velocity(s, x.t_meas_s, x.v_ned, params)
        else:
            s, _ = update_flow(s, x.t_meas_s, [w.w_ned for w in x.windows],
                               [w.w_cov_ned for w in x.windows], [w.gain_ned for w in x.windows],
                               params, x.M_ned, x.M_cov_ned)
    return propagate(s, t_end_s, params)


def _feed(est: TerrainEstimator, kind: int, x) -> None:
    (est.add_attitude, est.add_imu, est.add_velocity, est.add_flow)[kind](x)


def _arrivals(samples, flow_delay_s: float, vel_delay_s: float):
    """(t_arrival, kind, sample) by arrival: flow and velocity late, IMU and attitude on time
    (negative delays: the flows and velocity on time, the IMU and attitude that much late)."""
    if flow_delay_s >= 0:
        delay = {0: 0.0, 1: 0.0, 2: vel_delay_s, 3: flow_delay_s}
    else:
        delay = {0: -flow_delay_s, 1: -flow_delay_s, 2: 0.0, 3: 0.0}
    arr = [(t + delay[k], k, x) for t, k, x in samples]
    return sorted(arr, key=lambda e: (e[0], e[1]))


def test_zero_delay_equals_the_plain_filter():
    ds = simulate(11, duration_s=6.0, turn_rate_rad_s=0.4, matrix=True)
    samples = _samples(ds)
    est = TerrainEstimator(PARAMS, history_s=1.0)
    t0 = samples[0][0] - 1.0  # the estimator starts one history length before its first sample
    checked = 0
    for i, (t, k, x) in enumerate(samples):
        _feed(est, k, x)
        if k == 3 and i % 17 == 0:
            ref = plain_filter(samples[:i + 1], PARAMS, t0, t + 0.03)
            got = est.state_at(t + 0.03)
            assert np.allclose(got.x, ref.x, rtol=0, atol=1e-12)
            assert np.allclose(got.P, ref.P, rtol=0, atol=1e-12)
            checked += 1
    assert checked > 5
    assert est.replayed == 0 and est.too_old == 0


@pytest.mark.parametrize("tau_s, matrix", [(0.04, True), (0.1, True), (0.35, True), (0.1, False),
                                           (-0.03, True)])
def test_delayed_measurements_equal_a_filter_fed_in_true_time_order(tau_s, matrix):
    """Flows tau late (velocity tau/2); tau < 0: the telemetry is the later one (it arrives after
    the flows), which re-propagates too."""
    ds = simulate(12, duration_s=6.0, turn_rate_rad_s=0.4, matrix=matrix)
    samples = _samples(ds)
    arrivals = _arrivals(samples, tau_s, 0.5 * tau_s)
    est = TerrainEstimator(PARAMS, history_s=1.0)
    t0 = arrivals[0][2].t_meas_s - 1.0  # one history length before the first arrival
    checks = 0
    for j, (t_arr, k, x) in enumerate(arrivals):
        _feed(est, k, x)
        if j % 53 == 0 or j == len(arrivals) - 1:
            # what has arrived by now, applied in true time order
            known = {id(e[2]) for e in arrivals[:j + 1]}
            ref = plain_filter([e for e in samples if id(e[2]) in known], PARAMS, t0, t_arr)
            got = est.state_at(t_arr)
            assert np.allclose(got.x, ref.x, rtol=0, atol=1e-12), (t_arr, got.x - ref.x)
            assert np.allclose(got.P, ref.P, rtol=0, atol=1e-12)
            checks += 1
    assert checks > 5
    assert est.replayed > 0  # the late measurements really forced re-propagation
    # and the delay matters: applying the flows at their arrival time gives another answer
    if tau_s > 0:
        wrong = sorted([(t if k != 3 else t + tau_s, k, x) for t, k, x in samples],
                       key=lambda e: (e[0], e[1]))
        bad = plain_filter([(t, k, x if k != 3 else _shifted(x, tau_s)) for t, k, x in wrong],
                           PARAMS, t0, arrivals[-1][0])
        good = est.state_at(arrivals[-1][0])
        assert np.max(np.abs(bad.x - good.x)) > 1e-4


def _shifted(f, dt):
    return flow_measurement(f.t_meas_s + dt, f.w_ned, f.w_cov_ned, f.main.gain_ned, None, f.M_ned,
                            f.M_cov_ned)


def test_measurements_older_than_the_history_are_refused_and_counted():
    ds = simulate(13, duration_s=3.0)
    est = TerrainEstimator(PARAMS, history_s=0.5)
    for _t, k, x in _samples(ds):
        if k != 3:
            _feed(est, k, x)
    late = ds.flow[5]
    assert est.add_flow(late) is None
    assert est.too_old == 1
    recent = ds.flow[-2]
    est.add_flow(recent)
    assert est.too_old == 1


def _run_consistency(seed: int, duration_s: float, matrix: bool = True):
    ds = simulate(seed, duration_s=duration_s, v0_ned=(0.4, 0.3, 0.0), turn_rate_rad_s=0.6,
                  matrix=matrix)
    est = TerrainEstimator(PARAMS, history_s=1.0)
    nees, nis, times = [], [], []
    for t, k, x in _samples(ds):
        _feed(est, k, x)
        if k == 3:
            s = est.state
            e = s.x - ds.truth.x(t)
            nees.append(float(e @ np.linalg.solve(s.P, e)))
            info = est.last_update
            nis.append(info.nis if info is not None and info.t_s == t else np.nan)
            times.append(t - 100.0)
    return np.array(times), np.array(nees), np.array(nis)


def test_nees_and_nis_within_chi2_bounds_over_seeded_runs():
    """30 seeded runs whose truth follows the filter's model, flow as the planar flow matrix (the
    default measurement, 8 dof). After the initial transient (6 s) the run-averaged NEES (6 dof)
    and NIS stay inside their 99 % χ² bounds at nearly every update, their means near 6 and 8."""
    M = 30
    runs = [_run_consistency(seed, 14.0) for seed in range(M)]
    n = min(len(r[0]) for r in runs)
    t = runs[0][0][:n]
    nees = np.array([r[1][:n] for r in runs])
    nis = np.array([r[2][:n] for r in runs])
    lo6, hi6 = chi2.ppf([0.005, 0.995], 6 * M) / M
    lo8, hi8 = chi2.ppf([0.005, 0.995], 8 * M) / M
    late = t >= 6.0
    avg_nees = nees[:, late].mean(axis=0)
    frac_nees = np.mean((avg_nees >= lo6) & (avg_nees <= hi6))
    assert frac_nees >= 0.9, (frac_nees, avg_nees.mean())
    assert 0.85 * 6 <= avg_nees.mean() <= 1.15 * 6
    after = t >= 1.0
    avg_nis = np.nanmean(nis[:, after], axis=0)
    frac_nis = np.mean((avg_nis >= lo8) & (avg_nis <= hi8))
    assert frac_nis >= 0.9, (frac_nis, np.nanmean(avg_nis))
    assert 0.9 * 8 <= np.nanmean(avg_nis) <= 1.1 * 8


def test_nis_of_the_window_model_over_seeded_runs():
    """The same with the windows' flows w (3 dof): NIS consistent. (Its slope is observed only
    through the divergence against the vertical velocity, weakly, so its NEES is not tested.)"""
    M = 20
    runs = [_run_consistency(seed, 8.0, matrix=False) for seed in range(M)]
    n = min(len(r[0]) for r in runs)
    t = runs[0][0][:n]
    nis = np.array([r[2][:n] for r in runs])
    lo3, hi3 = chi2.ppf([0.005, 0.995], 3 * M) / M
    avg_nis = np.nanmean(nis[:, t >= 1.0], axis=0)
    assert np.mean((avg_nis >= lo3) & (avg_nis <= hi3)) >= 0.9
    assert 0.9 * 3 <= np.nanmean(avg_nis) <= 1.1 * 3


def test_slope_and_distance_converge_on_a_ramp():
    ds = simulate(21, duration_s=10.0, d0_m=5.0, v0_ned=(0.5, 0.0, 0.0), g0=(0.25, 0.0),
                  q_accel=0.05, q_d=0.0, q_g=0.0, sigma_w=0.004, matrix=True)
    est = TerrainEstimator(FilterParams(accel_noise_mps2_rthz=0.05))
    for _, k, x in _samples(ds):
        _feed(est, k, x)
    t_end = ds.truth.t[-1]
    e = est.estimate(t_end)
    d_true, v_true, g_true = ds.truth.at(t_end)
    assert e.valid
    assert abs(e.d_m - d_true) < 0.05 * d_true
    assert abs(np.degrees(e.slope_rad) - np.degrees(np.arctan(np.hypot(*g_true)))) < 1.0
    assert np.allclose(e.w_ned, v_true / d_true, atol=0.01)
    # the target frame: third axis the normal, w_t its coordinates
    assert np.allclose(e.R_ned_t[:, 2], e.normal_ned)
    assert np.allclose(e.R_ned_t @ e.w_t, e.w_ned)
    assert np.isclose(e.d_dot_mps, -e.normal_ned @ e.v_ned)
    assert e.nis == e.nis and e.innovation.shape == (8,)  # the traceless flow matrix


def test_a_new_plane_is_picked_up_after_persistent_rejections():
    """A jump of the terrain (step) makes every flow update fail the gate; after
    ``reset_after_rejections`` of them the distance is re-initialised and the estimate follows."""
    gain = window_gain_ned(np.array([0.0, 0.0, 1.0]))
    p = FilterParams(estimate_slope=False)
    est = TerrainEstimator(p)
    from groundstation.core.types import AttitudeSample, ImuSample, VelocitySample

    v = np.array([0.5, 0.0, 0.0])
    rng = np.random.default_rng(3)
    for i in range(150):
        t = 10.0 + i * 0.04
        d = 2.0 if t < 13.0 else 1.0
        est.add_attitude(AttitudeSample(t, t, np.array([1.0, 0, 0, 0]), np.zeros(3)))
        est.add_imu(ImuSample(t, t, np.zeros(3), np.array([0, 0, -GRAVITY_MPS2])))
        est.add_velocity(VelocitySample(t, t, v))
        est.add_flow(flow_measurement(t + 0.01, v / d + rng.normal(0, 0.003, 3),
                                      0.003**2 * np.eye(3), gain))
    e = est.estimate(16.0)
    assert e.n_resets >= 1
    assert e.n_flow_rejected >= p.reset_after_rejections
    assert abs(e.d_m - 1.0) < 0.05


def test_estimate_before_data_and_hover_are_defined():
    est = TerrainEstimator(PARAMS)
    assert est.estimate(0.0) is None
    from groundstation.core.types import VelocitySample

    est.add_velocity(VelocitySample(1.0, 1.0, np.zeros(3)))
    gain = window_gain_ned(np.array([0.0, 0.0, 1.0]))
    # hovering: no flow, no speed -> the distance is not observable, the estimate says so
    est.add_flow(flow_measurement(1.02, np.zeros(3), 1e-4 * np.eye(3), gain))
    e = est.estimate(1.1)
    assert e is not None and not e.valid
    assert np.isfinite(e.d_m) and e.d_m > 0
