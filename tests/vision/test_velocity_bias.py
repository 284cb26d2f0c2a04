"""Velocity-source integrity (issue 13 §1): the terrain estimator's velocity-bias filter."""

from __future__ import annotations

import numpy as np
import pytest

from groundstation.core import velocity_bias as vb
from groundstation.core.estimator import TerrainEstimator
from groundstation.core.terrain_models import I_V
from groundstation.core.terrain_params import FilterParams
from groundstation.core.types import PositionSample, VelocitySample

T0 = 100.0
DT = 0.1


def _flight(seed: int, bias_ned, duration_s: float = 40.0, *, positions: bool = True,
            jump_at_s: float | None = None, jump_m: float = 0.0):
    """A vehicle on a slowly changing course: (t, measured velocity, true velocity, position) at
    10 Hz. The velocity carries ``bias_ned`` and 0.05 m/s white noise; the position is the true one
    integrated, with its own 0.1 m / 60 s Gauss-Markov drift and 0.05 m white noise (as the
    simulator's GPS-like position), and ``jump_m`` added north from ``jump_at_s``."""
    rng = np.random.default_rng(seed)
    p = np.zeros(3)
    drift = np.zeros(3)
    a = np.exp(-DT / 60.0)
    out = []
    for k in range(int(duration_s / DT)):
        t = T0 + k * DT
        v = np.array([0.3 + 0.1 * np.sin(0.3 * k * DT), 0.05 * np.cos(0.2 * k * DT), 0.02])
        p = p + v * DT
        drift = a * drift + 0.1 * np.sqrt(1.0 - a * a) * rng.standard_normal(3)
        u = v + np.asarray(bias_ned, float) + 0.05 * rng.standard_normal(3)
        z = p + drift + 0.05 * rng.standard_normal(3)
        if jump_at_s is not None and k * DT >= jump_at_s:
            z = z + np.array([jump_m, 0.0, 0.0])
        out.append((t, u, v, z if positions else None))
    return out


def _run(samples, est: TerrainEstimator | None = None) -> TerrainEstimator:
    est = est or TerrainEstimator(FilterParams(), history_s=1.0)
    for t, u, _, z in samples:
        est.add_velocity(VelocitySample(t, t, u))
        if z is not None:
            est.add_position(PositionSample(t, t, z))
    return est


def _velocity_error(samples, last_s: float = 10.0) -> np.ndarray:
    """Mean of the terrain filter's velocity minus the true one over the last ``last_s``."""
    est = TerrainEstimator(FilterParams(), history_s=1.0)
    errs = []
    for t, u, v, z in samples:
        est.add_velocity(VelocitySample(t, t, u))
        if z is not None:
            est.add_position(PositionSample(t, t, z))
        if t >= samples[-1][0] - last_s:
            errs.append(est.state.x[I_V] - v)
    return np.mean(errs, axis=0)


@pytest.mark.parametrize("seed", [1, 2])
def test_a_constant_velocity_bias_is_recovered_and_removed(seed):
    bias = np.array([-0.015, 0.01, 0.005])  # ArduPilot's 5 % slow at 0.3 m/s, and more
    samples = _flight(seed, bias, duration_s=40.0)
    est = _run(samples)
    b = est.state.bias
    assert b is not None and b.n_position == len(samples) - 1 and b.n_gated == 0
    # within 1 cm/s after 40 s (the position's own 0.1 m drift limits it), and the filter knows
    # it to about that
    assert np.all(np.abs(b.bias_ned - bias) < 0.01), b.bias_ned - bias
    assert vb.bias_sigma(b) < 0.012
    assert vb.integrity(b, 0.05) is None
    # the terrain filter flies the de-biased velocity: over the last 10 s its mean error differs
    # from that of the same flight without positions (which carries the bias, and the constant-
    # velocity model's lag both share) by the bias
    err = _velocity_error(samples)
    plain = _velocity_error(_flight(seed, bias, duration_s=40.0, positions=False))
    assert np.all(np.abs((plain - err) - bias) < 0.01), (plain - err) - bias
    assert np.all(np.abs(err) < 0.015), err


def test_no_position_source_is_exactly_todays_filter():
    """Positions ignored (never fed) and a position-free run give bit-identical states; a run with
    positions differs (it de-biases)."""
    bias = np.array([0.02, 0.0, 0.0])
    without = _run(_flight(4, bias, duration_s=8.0, positions=False))
    again = _run(_flight(4, bias, duration_s=8.0, positions=False))
    assert np.array_equal(without.state.x, again.state.x)
    assert np.array_equal(without.state.P, again.state.P)
    assert without.state.bias is None
    est = without.estimate(T0 + 8.0)
    assert est is not None and est.bias is None and np.array_equal(est.velocity_bias_ned, np.zeros(3))
    assert vb.integrity(None, 0.05) is None
    assert "no position source" in vb.describe(None)
    withp = _run(_flight(4, bias, duration_s=8.0))
    assert not np.array_equal(withp.state.x, without.state.x)


def test_a_late_position_is_applied_at_its_measurement_time():
    """Positions arriving 0.4 s late (inside the history) give the state of the in-order run."""
    bias = np.array([-0.02, 0.01, 0.0])
    samples = _flight(5, bias, duration_s=10.0)
    in_order = _run(samples)
    late = TerrainEstimator(FilterParams(), history_s=1.0)
    queue: list[tuple[float, PositionSample]] = []
    for t, u, _, z in samples:
        late.add_velocity(VelocitySample(t, t, u))
        queue.append((t + 0.4, PositionSample(t, t + 0.4, z)))
        while queue and queue[0][0] <= t + 1e-9:
            late.add_position(queue.pop(0)[1])
    for _, s in queue:
        late.add_position(s)
    assert late.replayed > 0
    assert np.allclose(late.state.bias.x, in_order.state.bias.x, rtol=0, atol=1e-12)
    assert np.allclose(late.state.x, in_order.state.x, rtol=0, atol=1e-12)


def test_a_position_velocity_disagreement_raises_the_alarm():
    """A 5 m position jump is refused by the gate (the alarm names the disagreement) and, once it
    persists, re-anchored; a large bias is reported beyond the limit."""
    samples = _flight(6, np.zeros(3), duration_s=30.0, jump_at_s=20.0, jump_m=5.0)
    est = _run(samples[:201])  # the first sample after the jump
    b = est.state.bias
    assert b.gated_run == 1 and b.n_gated == 1
    why = vb.integrity(b, 0.05)
    assert why is not None and "disagree" in why
    est = _run(samples[201:], est)
    b = est.state.bias
    assert b.n_resets == 1 and b.gated_run == 0
    assert vb.integrity(b, 0.05) is None  # re-anchored: agreeing again
    assert np.all(np.abs(b.bias_ned) < 0.02)  # the jump did not become a bias
    big = _run(_flight(7, np.array([0.15, 0.0, 0.0]), duration_s=30.0))
    why = vb.integrity(big.state.bias, 0.05)
    assert why is not None and "beyond 0.05 m/s" in why


def test_bad_parameters_are_refused():
    with pytest.raises(ValueError, match="bias_walk_mps_rthz"):
        vb.BiasParams(bias_walk_mps_rthz=0.0)
    with pytest.raises(ValueError, match="gate_probability"):
        vb.BiasParams(gate_probability=1.0)
