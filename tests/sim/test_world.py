"""The world contract (notes/WORLD_API.md): clock, frames, latency, drops, contact, truth, seeds."""

from __future__ import annotations

import hashlib
import math

import numpy as np
import pytest

from drivers.sim.world import SimFrame, VehicleCommand, World
from groundstation.config import load_config, load_scenario
from groundstation.core.frames import GRAVITY_MPS2, euler_to_quat

LEVEL = np.array([1.0, 0.0, 0.0, 0.0])


def _world(*overrides: str, scenario: str | None = None) -> World:
    base = ["sim.camera.noise_std=0", *overrides]
    cfg = load_scenario(scenario, base) if scenario else load_config(None, base)
    return World(cfg)


def _fly(w: World, height_m: float = 1.0) -> None:
    """Put the vehicle in hover at a height (bypassing take-off) with a level command."""
    body = w.vehicle.body
    p = body.p_ned.copy()
    p[2] = w.terrain.ground_z_ned(p) - height_m
    body.set_state(p, np.zeros(3), np.eye(3), np.zeros(3))
    w.vehicle.motors.thrust_n = w.hover_thrust_n
    w._state = 0  # flying
    w._skip_contact = 0
    w.set_command(VehicleCommand(LEVEL, w.hover_thrust_n))


def test_clock_is_integer_ticks():
    w = _world()
    assert w.dt_s == 1.0 / 400.0 and w.tick == 0 and w.t_s == 0.0
    w.step(1000)
    assert w.tick == 1000 and w.t_s == 1000 * w.dt_s


def test_starts_landed_on_the_terrain_with_motors_stopped():
    w = _world()
    tr = w.truth
    assert tr.landed and tr.on_ground and not tr.collided
    assert np.allclose(tr.p_ned, 0.0)
    assert abs(tr.clearance_m - w.cfg.sim.vehicle.gear_height_m) < 1e-12
    assert np.allclose(tr.specific_force_frd, [0, 0, -GRAVITY_MPS2])
    w.step(800)  # nothing happens without a command
    assert np.allclose(w.truth.p_ned, 0.0) and w.truth.landed


def test_true_thrust_curve_is_exposed():
    w = _world("sim.vehicle.hover_throttle=0.36")
    assert abs(w.hover_throttle - 0.36) < 1e-12
    assert abs(w.thrust_max_n * 0.36 - w.mass_kg * GRAVITY_MPS2) < 1e-9
    assert w.mass_kg == 0.85


def test_frames_at_25_hz_delivered_after_the_latency_in_order():
    w = _world("sim.camera.latency_s=0.08", "sim.camera.jitter_s=0.004")
    frames: list[SimFrame] = []
    for _ in range(400):  # 2 s in steps of 5 ms
        w.step(2)
        for f in w.pop_frames():
            assert f.t_deliver_s <= w.t_s + 1e-9
            frames.append(f)
    assert w.frames_captured == 51  # t = 0, 0.04, ..., 2.0
    caps = np.array([f.t_capture_s for f in frames])
    assert np.allclose(np.diff(caps), 0.04)
    lat = np.array([f.t_deliver_s - f.t_capture_s for f in frames])
    assert abs(lat.mean() - 0.08) < 0.003 and lat.max() < 0.08 + 3 * 0.004 + 1e-9
    assert np.all(np.diff([f.t_deliver_s for f in frames]) >= 0)
    assert [f.seq for f in frames] == list(range(len(frames)))
    assert frames[0].image.shape == (240, 320) and frames[0].image.dtype == np.uint8
    assert frames[3].truth.t_s == frames[3].t_capture_s


def test_scripted_dropout_and_random_drops():
    w = _world("sim.camera.dropouts=[{t_s = 1.0, duration_s = 0.5}]")
    got = []
    for _ in range(100):
        w.step(10)
        got += w.pop_frames()
    caps = np.array([f.t_capture_s for f in got])
    assert not np.any((caps >= 1.0 - 1e-9) & (caps < 1.5 - 1e-9))
    assert w.frames_dropped == 13  # 1.00, 1.04, ..., 1.48
    seqs = [f.seq for f in got]
    assert seqs[24] == 24 and seqs[25] == 38  # a gap in the sequence numbers marks the cut
    w2 = _world("sim.camera.drop_prob=0.3")
    w2.step(4000)
    n = w2.frames_captured
    assert abs(w2.frames_dropped / n - 0.3) < 0.1
    assert len(w2.pop_frames()) == n - w2.frames_dropped - sum(
        1 for f in w2._pending)


def test_take_off_hover_and_soft_landing():
    w = _world()
    w.set_command(VehicleCommand(LEVEL, 1.3 * w.hover_thrust_n))
    w.step(400)
    assert not w.truth.landed and w.truth.p_ned[2] < -0.1
    # descend at 0.3 m/s with a vertical-speed loop on the thrust
    for _ in range(4000):
        v_z = w.truth.v_ned[2]
        thrust = w.hover_thrust_n + w.mass_kg * 3.0 * (v_z - 0.3)
        w.set_command(VehicleCommand(LEVEL, max(0.0, thrust)))
        w.step(4)
        if w.truth.landed:
            break
    assert w.truth.landed and w.collision is None, w.truth
    assert abs(w.truth.clearance_m - w.cfg.sim.vehicle.gear_height_m) < 1e-9


def test_falling_from_height_is_a_collision_and_stops_the_vehicle():
    w = _world()
    _fly(w, 3.0)
    w.set_command(None)  # motors stopped in the air
    w.step(2000)
    tr = w.truth
    assert tr.collided and not tr.landed and w.collision is not None
    assert w.collision.speed_mps > 3.0
    assert abs(w.collision.p_ned[2] - w.terrain.ground_z_ned(w.collision.p_ned)) < 0.2
    assert np.allclose(tr.v_ned, 0.0)
    p = tr.p_ned.copy()
    w.set_command(VehicleCommand(LEVEL, 2 * w.hover_thrust_n))
    w.step(400)
    assert np.allclose(w.truth.p_ned, p)  # stays stopped


def test_flying_into_a_step_is_a_collision():
    w = _world(scenario="step")
    _fly(w, 0.15)
    w.vehicle.body.v_ned = np.array([1.5, 0.0, 0.0])
    w.step(4000)
    assert w.collision is not None
    s = w.terrain.course_s(w.collision.p_ned)
    assert 4.0 - 0.3 < s < 4.0  # at the riser (arm or feet hit it)


def test_truth_over_the_ramp():
    w = _world(scenario="paper-experiment")
    _fly(w, 1.0)
    body = w.vehicle.body
    body.p_ned = np.array([5.0, 0.0, body.p_ned[2]])
    body.p_ned[2] = w.terrain.ground_z_ned(body.p_ned) - 1.0
    body.v_ned = np.array([0.3, 0.0, 0.0])
    w.step(1)
    tr = w.truth
    alpha = math.atan(0.25)
    assert np.allclose(tr.normal_ned, [math.sin(alpha), 0.0, math.cos(alpha)])
    assert abs(tr.height_above_terrain_m - (1.0 + 0.3 * w.dt_s * 0.25 - tr.v_ned[2] * 0)) < 0.01
    assert abs(tr.clearance_m - tr.height_above_terrain_m * math.cos(alpha)) < 1e-9
    assert np.allclose(tr.w_ned, tr.v_ned / tr.clearance_m)


def test_attitude_command_is_tracked_and_sensors_read_it():
    w = _world()
    _fly(w, 2.0)
    q_d = euler_to_quat(math.radians(5.0), math.radians(-8.0), math.radians(30.0))
    w.set_command(VehicleCommand(q_d, w.hover_thrust_n))
    w.step(1200)
    att = w.attitude()
    assert abs(abs(float(att.q_ned_frd @ q_d)) - 1.0) < 1e-3  # within ~1 deg (AHRS error)
    imu = w.imu()
    assert imu.gyro_frd.shape == (3,) and imu.accel_frd.shape == (3,)
    assert w.velocity().v_ned.shape == (3,) and w.position().p_ned.shape == (3,)
    b = w.battery()
    assert 10.0 < b.voltage_v < 12.7 and b.current_a > 5.0 and b.remaining_pct < 100.0


def test_pilot_events_pop_at_their_time():
    w = _world("sim.pilot_events=[{t_s = 0.5, kind = \"mode\", value = \"ALT_HOLD\"}, "
               "{t_s = 1.0, kind = \"disarm\"}]")
    w.step(100)
    assert w.pop_pilot_events() == []
    w.step(100)
    ev = w.pop_pilot_events()
    assert len(ev) == 1 and ev[0].kind == "mode" and ev[0].value == "ALT_HOLD" and ev[0].t_s == 0.5
    w.step(400)
    assert [e.kind for e in w.pop_pilot_events()] == ["disarm"]
    assert w.pop_pilot_events() == []


def _run_signature(w: World) -> tuple[str, str, list[float]]:
    h_truth = hashlib.sha256()
    h_img = hashlib.sha256()
    reads = []
    w.set_command(VehicleCommand(LEVEL, 1.2 * w.hover_thrust_n))
    for k in range(60):
        if k == 20:
            w.set_command(VehicleCommand(euler_to_quat(0.05, -0.05, 0.0), w.hover_thrust_n))
        w.step(16)
        tr = w.truth
        h_truth.update(np.concatenate([tr.p_ned, tr.v_ned, tr.q_ned_frd, tr.omega_frd]).tobytes())
        for f in w.pop_frames():
            h_img.update(f.image.tobytes())
        reads += list(w.imu().gyro_frd) + list(w.velocity().v_ned)
    return h_truth.hexdigest(), h_img.hexdigest(), reads


def test_same_seed_same_run_bit_for_bit():
    over = ("sim.camera.noise_std=2.0", "sim.wind.turbulence_std_mps=0.5",
            "sim.camera.drop_prob=0.1")
    a = _run_signature(World(load_config(None, over)))
    b = _run_signature(World(load_config(None, over)))
    assert a == b
    c = _run_signature(World(load_config(None, (*over, "sim.seed=2"))))
    assert c[0] != a[0] and c[1] != a[1] and c[2] != a[2]


@pytest.mark.parametrize("scenario", ["paper-sim", "paper-experiment", "flat", "step", "wind",
                                      "video-dropout"])
def test_every_scenario_builds_a_world(scenario):
    w = World(load_scenario(scenario))
    assert w.truth.landed
    w.step(40)
    frames = w.pop_frames()
    assert w.frames_captured == 3 and all(f.image.std() > 10 for f in frames)


def test_motion_blur_over_the_exposure():
    sharp, blurred = (_world(f"sim.camera.exposure_s={e}", "sim.camera.blur_samples=6")
                      for e in (0.0, 0.03))
    for w in (sharp, blurred):
        _fly(w, 1.0)
        w.vehicle.body.v_ned = np.array([2.0, 0.0, 0.0])
        w.step(80)
    a, b = sharp.pop_frames()[-1], blurred.pop_frames()[-1]
    assert a.seq == b.seq > 0
    assert a.t_capture_s == b.t_capture_s
    # blur along the motion (image rows: camera y = body backward) lowers the row gradients
    ga = np.abs(np.diff(a.image.astype(float), axis=0)).mean()
    gb = np.abs(np.diff(b.image.astype(float), axis=0)).mean()
    assert gb < 0.8 * ga
