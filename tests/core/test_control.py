"""Control output: law (11), the attitude/thrust split and the limits (one place)."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from groundstation.core.control import (
    ControlInput,
    ControllerConfig,
    ControlLimits,
    Reference,
    TerrainFollowingController,
    attitude_from_thrust_vector,
    hover_command,
    law_11,
    limit_thrust_vector,
)
from groundstation.core.frames import (
    GRAVITY_MPS2,
    frame_from_normal_and_heading,
    quat_to_rot,
    spherical_direction,
    tilt_of,
    yaw_of,
)

MG = 0.85 * GRAVITY_MPS2


def _ref(yaw=0.3):
    return Reference(omega_star=0.3, v_star_mps=0.3, yaw_rad=yaw, course_ned=np.array([1.0, 0, 0]))


def test_hover_is_level_at_mg():
    c = TerrainFollowingController(ControllerConfig())
    # at the set-point: w_xt = omega*, no divergence, moving at v*
    inp = ControlInput(t_s=0.0, w_t=np.array([0.3, 0, 0]), v_ned=np.array([0.3, 0, 0]),
                       R_ned_t=np.eye(3), hover_thrust_n=MG)
    cmd = c.step(inp, _ref())
    R = quat_to_rot(cmd.q_ned_frd)
    assert cmd.thrust_n == pytest.approx(MG, rel=1e-12)
    assert tilt_of(R) == pytest.approx(0.0, abs=1e-12)
    assert yaw_of(R) == pytest.approx(0.3, abs=1e-12)
    assert cmd.saturated == ()


def test_law_11_sign_and_hover_term():
    eta = spherical_direction(np.radians(14), 0)
    assert law_11(0.3, 0.0, 0.3, 2.0, 1.0, MG, eta) == pytest.approx(MG * np.cos(np.radians(14)))
    # too close (w_x > omega*) -> more thrust along eta' (pushes away from the terrain)
    assert law_11(0.5, 0.0, 0.3, 2.0, 1.0, MG, [0, 0, 1]) > MG
    # approaching (w_z > 0 means v towards the terrain) -> more thrust
    assert law_11(0.3, 0.2, 0.3, 2.0, 1.0, MG, [0, 0, 1]) > MG


def test_closed_loop_sign_on_flat_ground():
    """Too low: thrust above m g; too high: below; the vector points up."""
    c = TerrainFollowingController(ControllerConfig())
    for d, expect_more in [(0.5, True), (2.0, False)]:
        inp = ControlInput(0.0, np.array([0.3 / d, 0, 0]), np.array([0.3, 0, 0]), np.eye(3), MG)
        cmd = c.step(inp, _ref())
        assert (cmd.thrust_n > MG) == expect_more


@given(st.floats(-3, 3), st.floats(-3, 3), st.floats(-3, 3), st.floats(-np.pi, np.pi))
def test_limits_respected_and_yaw_held(wx, wz, vx, yaw):
    cfg = ControllerConfig(limits=ControlLimits(np.radians(20), 1.0, 14.0))
    c = TerrainFollowingController(cfg)
    inp = ControlInput(0.0, np.array([wx, 0.0, wz]), np.array([vx, 0.5 * vx, 0]), np.eye(3), MG)
    cmd = c.step(inp, _ref(yaw))
    R = quat_to_rot(cmd.q_ned_frd)
    assert tilt_of(R) <= np.radians(20) + 1e-9
    assert 1.0 - 1e-9 <= cmd.thrust_n <= 14.0 + 1e-9
    # the body x axis points along the held yaw (projected on the horizontal)
    assert np.cos(yaw_of(R) - yaw) > 1 - 1e-9


def test_limit_thrust_vector_reports_what_saturated():
    lim = ControlLimits(np.radians(20), 1.0, 12.0)
    u, act = limit_thrust_vector(np.array([10.0, 0, 5.0]), lim)
    assert "tilt" in act and np.degrees(np.arctan2(u[0], u[2])) == pytest.approx(20.0)
    u, act = limit_thrust_vector(np.array([0.0, 0, 30.0]), lim)
    assert act == ("thrust_max",) and u[2] == 12.0
    u, act = limit_thrust_vector(np.array([0.0, 0, -3.0]), lim)  # demands a downward force
    assert act == ("thrust_min",) and u[2] == 1.0


def test_attitude_from_thrust_vector_points_body_z_along_u():
    u = np.array([1.0, -2.0, 8.0])
    q, T = attitude_from_thrust_vector(u, 1.0)
    assert T == pytest.approx(np.linalg.norm(u))
    assert np.allclose(quat_to_rot(q)[:, 2], u / T)


def test_on_a_known_slope_the_law_acts_along_the_normal():
    eta = spherical_direction(np.radians(14), 0)
    Rt = frame_from_normal_and_heading(eta, [1, 0, 0])
    c = TerrainFollowingController(ControllerConfig())
    v = Rt @ np.array([0.3, 0, 0])  # moving along the slope at v*
    inp = ControlInput(0.0, np.array([0.3, 0, 0]), v, Rt, MG)
    cmd = c.step(inp, _ref(0.0))
    # equilibrium: hover (gravity compensation only)
    assert cmd.thrust_n == pytest.approx(MG, rel=1e-9)
    assert tilt_of(quat_to_rot(cmd.q_ned_frd)) == pytest.approx(0.0, abs=1e-9)


def test_hover_command_and_reset():
    cmd = hover_command(1.0, 0.5, MG, ControlLimits())
    assert cmd.thrust_n == pytest.approx(MG) and tilt_of(quat_to_rot(cmd.q_ned_frd)) < 1e-12
    c = TerrainFollowingController(ControllerConfig())
    inp = ControlInput(0.0, np.array([0.3, 0, 0]), np.zeros(3), np.eye(3), MG)
    c.step(inp, _ref())
    c.step(ControlInput(0.1, inp.w_t, inp.v_ned, inp.R_ned_t, MG), _ref())
    assert c.state.int_x != 0.0
    c.reset()
    assert c.state.int_x == 0.0 and c.state.t_last_s is None
