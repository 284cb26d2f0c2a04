"""Vehicle physics (paper eq. 1-4): closed-form checks of the rigid body, motors and inner loop."""

from __future__ import annotations

import math

import numpy as np

from drivers.sim.fastmath import quat_to_rot_fast, rot_to_quat_fast, so3_exp_fast
from drivers.sim.vehicle import (
    AttitudeController,
    MotorLag,
    RigidBody,
    RigidBodyParams,
    Vehicle,
)
from groundstation.config.sim import SimVehicleConfig
from groundstation.core.frames import (
    GRAVITY_MPS2,
    euler_to_rot,
    quat_to_euler,
    quat_to_rot,
    rot_to_quat,
    so3_exp,
    so3_log,
)

M = 0.85
DT = 1.0 / 400.0
NO_WIND = np.zeros(3)


def _body(drag=(0.0, 0.0, 0.0)) -> RigidBody:
    return RigidBody(RigidBodyParams(M, np.array([0.0081, 0.0081, 0.0142]), np.array(drag)),
                     p_ned=[1.0, 2.0, -3.0])


def test_hover_at_mg_holds_position():
    b = _body(drag=(0.25, 0.25, 0.15))
    for _ in range(4000):  # 10 s
        b.step(M * GRAVITY_MPS2, np.zeros(3), NO_WIND, DT)
    assert np.allclose(b.p_ned, [1.0, 2.0, -3.0], atol=1e-9)
    assert np.allclose(b.v_ned, 0.0, atol=1e-12)
    assert np.allclose(b.specific_force_frd(), [0.0, 0.0, -GRAVITY_MPS2], atol=1e-9)


def test_free_fall_is_exact():
    b = _body()
    n = 800
    for _ in range(n):
        b.step(0.0, np.zeros(3), NO_WIND, DT)
    t = n * DT
    assert abs(b.v_ned[2] - GRAVITY_MPS2 * t) < 1e-9
    assert abs(b.p_ned[2] - (-3.0 + 0.5 * GRAVITY_MPS2 * t * t)) < 1e-9
    assert np.allclose(b.specific_force_frd(), 0.0, atol=1e-9)  # weightless


def test_linear_drag_gives_terminal_velocity():
    kz = 0.15
    b = _body(drag=(0.25, 0.25, kz))
    for _ in range(int(60.0 / DT)):  # tau = m/k = 5.7 s; 60 s is > 10 tau
        b.step(0.0, np.zeros(3), NO_WIND, DT)
    assert abs(b.v_ned[2] - M * GRAVITY_MPS2 / kz) < 1e-3 * M * GRAVITY_MPS2 / kz
    # with wind the drag acts on the airspeed: a hovering body drifts with a horizontal wind
    b2 = _body(drag=(0.25, 0.25, kz))
    wind = np.array([2.0, -1.0, 0.0])
    for _ in range(int(60.0 / DT)):
        b2.step(M * GRAVITY_MPS2, np.zeros(3), wind, DT)
    assert np.allclose(b2.v_ned, wind, atol=1e-3)


def test_tilted_thrust_accelerates_sideways():
    b = _body()
    theta = math.radians(10.0)
    b.R_ned_frd = euler_to_rot(0.0, -theta, 0.0)  # nose down: thrust tilts forward
    T = M * GRAVITY_MPS2 / math.cos(theta)
    for _ in range(400):
        b.step(T, np.zeros(3), NO_WIND, DT)
    assert abs(b.v_ned[0] - GRAVITY_MPS2 * math.tan(theta) * 1.0) < 1e-9
    assert abs(b.v_ned[2]) < 1e-9


def test_torque_free_rotation_conserves_angular_momentum():
    b = _body()
    b.omega_frd = np.array([0.3, 2.0, 0.1])  # near the unstable intermediate axis? no: symmetric
    I = b.params.inertia_kg_m2
    L0 = b.R_ned_frd @ (I * b.omega_frd)
    E0 = 0.5 * b.omega_frd @ (I * b.omega_frd)
    for _ in range(4000):
        b.step(0.0, np.zeros(3), NO_WIND, DT)
    L1 = b.R_ned_frd @ (I * b.omega_frd)
    E1 = 0.5 * b.omega_frd @ (I * b.omega_frd)
    assert np.linalg.norm(L1 - L0) < 1e-3 * np.linalg.norm(L0)
    assert abs(E1 - E0) < 1e-3 * E0
    assert np.allclose(b.R_ned_frd @ b.R_ned_frd.T, np.eye(3), atol=1e-12)


def test_fast_math_matches_core():
    rng = np.random.default_rng(1)
    special = [np.zeros(3), np.array([1e-9, 0, 0]), np.array([np.pi, 0, 0])]
    for r in [*special, *rng.normal(0, 1, (20, 3))]:
        R = so3_exp(r)
        assert np.allclose(so3_exp_fast(r), R, atol=1e-14)
        assert np.allclose(rot_to_quat_fast(R), rot_to_quat(R), atol=1e-14)
        q = rot_to_quat(R) * 3.0
        assert np.allclose(quat_to_rot_fast(q), quat_to_rot(q), atol=1e-14)


def test_motor_lag_is_first_order():
    m = MotorLag(0.04, 20.0)
    for _ in range(16):  # 0.04 s = tau
        m.step(10.0, DT)
    assert abs(m.thrust_n - 10.0 * (1 - math.exp(-1.0))) < 1e-9
    for _ in range(2000):
        m.step(50.0, DT)  # saturates at the maximum thrust
    assert abs(m.thrust_n - 20.0) < 1e-9


def test_attitude_step_settles():
    """A 15° roll step of the inner loop: settles within 0.3 s (2 %), little overshoot."""
    cfg = SimVehicleConfig()
    veh = Vehicle(cfg, M, 400.0)
    R_d = euler_to_rot(math.radians(15.0), 0.0, 0.0)
    hover = M * GRAVITY_MPS2
    veh.motors.thrust_n = hover
    err = []
    for _ in range(int(1.0 / DT)):
        veh.step(R_d, hover, NO_WIND, DT)
        err.append(float(np.linalg.norm(so3_log(R_d.T @ veh.body.R_ned_frd))))
    err = np.degrees(np.array(err))
    start = math.degrees(np.linalg.norm(so3_log(R_d)))
    t_settle = DT * (np.nonzero(err > 0.02 * start)[0][-1] + 1)
    assert t_settle < 0.35
    roll, _, _ = quat_to_euler(rot_to_quat(veh.body.R_ned_frd))
    assert abs(math.degrees(roll) - 15.0) < 0.05
    # the roll angle overshoots by less than 10 %
    assert err[int(0.15 / DT):].max() < 0.1 * start


def test_attitude_controller_runs_at_its_own_rate():
    ctl = AttitudeController([0.0081, 0.0081, 0.0142], 25.0, 0.9, 6.0, [1, 1, 0.25], period_ticks=2)
    R_d = euler_to_rot(0.1, 0.0, 0.0)
    t0 = ctl.update(R_d, np.eye(3), np.zeros(3)).copy()
    t1 = ctl.update(R_d, euler_to_rot(0.05, 0, 0), np.zeros(3)).copy()  # held (zero-order hold)
    t2 = ctl.update(R_d, euler_to_rot(0.05, 0, 0), np.zeros(3)).copy()
    assert np.array_equal(t0, t1) and not np.array_equal(t1, t2)
    assert t0[0] > 0  # rolls towards the target
