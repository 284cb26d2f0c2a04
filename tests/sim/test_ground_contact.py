"""Resting on the terrain (issue 12 §5): Coulomb friction holds the feet until the force along the
terrain beats mu times the normal force, then they slide against it; never through the terrain; a
tilted thrust pushes the vehicle along; tilted too far it tips over; touchdowns are recorded."""

from __future__ import annotations

import math

import numpy as np

from drivers.sim.world import VehicleCommand, World
from groundstation.config import load_config
from groundstation.core.frames import GRAVITY_MPS2, euler_to_quat

LEVEL = np.array([1.0, 0.0, 0.0, 0.0])
MU = 0.6


def _world(*overrides: str) -> World:
    return World(load_config(None, ["sim.camera.noise_std=0", "sim.camera.rate_hz=1",
                                    f"sim.vehicle.friction_mu={MU}", *overrides]))


def _on_ramp(slope_pct: float, *overrides: str) -> World:
    return _world(f'sim.terrain.segments=[{{kind="ramp", slope_pct={slope_pct}, length_m=40.0}}]',
                  "sim.terrain.start_s_m=20.0", *overrides)


def _specific_force_ned(w: World) -> np.ndarray:
    tr = w.truth
    return tr.R_ned_frd @ tr.specific_force_frd


def test_resting_on_a_slope_below_the_friction_angle_holds():
    w = _on_ramp(40.0)  # 21.8 deg < atan(0.6) = 31 deg
    p0 = w.truth.p_ned.copy()
    w.set_command(VehicleCommand(w.truth.q_ned_frd, 0.05 * w.hover_thrust_n))  # idle, armed
    w.step(800)
    tr = w.truth
    assert tr.landed and not tr.collided
    assert np.allclose(tr.p_ned, p0, atol=1e-12) and np.allclose(tr.v_ned, 0.0)
    # what the accelerometer says: resting (gravity's reaction only)
    np.testing.assert_allclose(_specific_force_ned(w), [0, 0, -GRAVITY_MPS2], atol=1e-9)


def test_on_a_steeper_slope_it_slides_down_along_the_terrain_not_through_it():
    w = _on_ramp(80.0, "sim.vehicle.drag_n_s_per_m=[0.0, 0.0, 0.0]")  # 38.7 deg, no drag
    alpha = math.atan(0.8)
    gear = w.cfg.sim.vehicle.gear_height_m
    p0 = w.truth.p_ned.copy()
    w.step(400)  # 1 s, motors stopped
    tr = w.truth
    assert tr.landed and not tr.collided
    assert abs(tr.clearance_m - gear) < 1e-6  # on the facet, not in it
    assert abs(float(tr.v_ned @ tr.normal_ned)) < 1e-9
    a_expected = GRAVITY_MPS2 * (math.sin(alpha) - MU * math.cos(alpha))
    speed = float(np.linalg.norm(tr.v_ned))
    assert abs(speed - a_expected * 1.0) < 0.05 * a_expected * 1.0
    assert float(tr.p_ned[0] - p0[0]) < -0.1  # downhill: back along the rising ramp


def test_a_tilted_thrust_pushes_it_along_the_ground_a_small_tilt_does_not():
    for pitch_deg, moves in ((-3.0, False), (-15.0, True)):
        w = _world()
        z0 = float(w.truth.p_ned[2])
        q = euler_to_quat(0.0, math.radians(pitch_deg), 0.0)
        w.set_command(VehicleCommand(q, 0.9 * w.hover_thrust_n))  # 0.9 of hover: stays down
        w.step(800)
        tr = w.truth
        assert tr.landed and not tr.collided, (pitch_deg, w.collision)
        assert abs(float(tr.p_ned[2]) - z0) < 1e-9  # never into the ground, never lifted
        if moves:
            assert float(tr.v_ned[0]) > 0.3 and float(tr.p_ned[0]) > 0.2, tr.v_ned
        else:
            assert np.allclose(tr.v_ned, 0.0) and abs(float(tr.p_ned[0])) < 1e-12


def test_tilted_beyond_the_limit_on_its_feet_it_tips_over():
    w = _world()
    w.set_command(VehicleCommand(euler_to_quat(0.0, math.radians(-45.0), 0.0), 0.9 * w.hover_thrust_n))
    w.step(800)
    assert w.truth.collided and w.collision is not None and "tipped over" in w.collision.reason


def test_a_gentle_touchdown_is_recorded_and_lift_off_needs_the_weight_beaten():
    w = _world()
    body = w.vehicle.body
    p = body.p_ned.copy()
    p[2] -= 0.3
    body.set_state(p, np.zeros(3), np.eye(3), np.zeros(3))
    w.vehicle.motors.thrust_n = w.hover_thrust_n
    w._state = 0  # flying, 0.3 m up
    w.set_command(VehicleCommand(LEVEL, 0.9 * w.hover_thrust_n))
    t_landed = None
    for _ in range(800):
        w.step(1)
        if t_landed is None and w.truth.landed:
            t_landed = w.t_s
    assert t_landed is not None and not w.truth.collided
    assert len(w.touchdowns_s) == 1 and abs(w.touchdowns_s[0] - t_landed) <= w.dt_s + 1e-12
    w.set_command(VehicleCommand(LEVEL, 0.99 * w.hover_thrust_n))
    w.step(200)
    assert w.truth.landed
    w.set_command(VehicleCommand(LEVEL, 1.1 * w.hover_thrust_n))
    w.step(200)
    assert not w.truth.on_ground and len(w.touchdowns_s) == 1
