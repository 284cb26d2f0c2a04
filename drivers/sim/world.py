"""The simulated world: vehicle over terrain, its sensors and its camera, on an integer-tick clock.

Implements the contract of notes/WORLD_API.md for the autopilot emulator (drivers/sim/autopilot)
and the runner. Everything comes from the configuration (``cfg.sim`` for the truth, ``cfg.camera``
for the camera unless ``cfg.sim.camera.file`` names the TRUE camera) and is seeded by
``cfg.sim.seed``: the same configuration and the same sequence of calls give the same run, bit for
bit.

World frame: NED with the origin at the vehicle's centre of mass at the start; the vehicle starts
landed (motors stopped) on the terrain at the take-off point, ``sim.terrain.start_s_m`` along the
profile. Camera frames are captured at their tick (``sim.camera.rate_hz``), rendered then, and
handed out by :meth:`World.pop_frames` once their delivery time (capture + latency + jitter, in
order) has come; dropped frames (random or scripted dropouts) are counted and never appear.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import deque
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from drivers.sim.fastmath import quat_to_rot_fast, rot_to_quat_fast
from drivers.sim.ground import ground_step
from drivers.sim.render import Renderer, RenderOptions
from drivers.sim.sensors import (
    AhrsModel,
    AttitudeReading,
    BatteryModel,
    BatteryReading,
    ImuModel,
    ImuReading,
    PositionModel,
    PositionReading,
    VelocityModel,
    VelocityReading,
)
from drivers.sim.state import (
    CollisionRecord,
    PilotEvent,
    SimFrame,
    TruthState,
    VehicleCommand,
)
from drivers.sim.terrain import Terrain
from drivers.sim.texture import TextureSpec, shared_texture
from drivers.sim.vehicle import Vehicle
from drivers.sim.wind import WindModel
from groundstation.config import Config, from_dict
from groundstation.config.root import CONFIG_DIR, read_toml
from groundstation.config.sections import CameraConfig
from groundstation.config.sim import DropoutConfig
from groundstation.core.camera import CameraModel
from groundstation.core.frames import GRAVITY_MPS2, frame_from_normal_and_heading

Arr = NDArray[np.float64]
log = logging.getLogger(__name__)

__all__ = [
    "AttitudeReading", "BatteryReading", "CollisionRecord", "ImuReading", "PilotEvent",
    "PositionReading", "SimFrame", "TruthState", "VehicleCommand", "VelocityReading", "World",
    "load_true_camera",
]

#: contact at or below these speeds, upright, is a landing (WORLD_API.md)
LAND_MAX_NORMAL_MPS = 1.0
LAND_MAX_TANGENTIAL_MPS = 0.5
LAND_MAX_TILT_DEG = 30.0


def load_true_camera(cfg: Config) -> CameraModel:
    """The TRUE camera: ``cfg.sim.camera.file`` (a camera TOML) or else the ground station's."""
    path = cfg.sim.camera.file
    if not path:
        return cfg.camera.model_at()
    p = Path(path)
    if not p.is_absolute() and not p.exists():
        p = CONFIG_DIR / p
    data = read_toml(p)
    table = data.get("camera", data)
    cam_cfg = from_dict(CameraConfig, {k: v for k, v in table.items() if k != "file"},
                        source=str(p), prefix="camera.")
    return cam_cfg.model_at()


class _State:
    FLYING = 0
    LANDED = 1
    CRASHED = 2


class World:
    """See the module docstring and notes/WORLD_API.md."""

    def __init__(self, cfg: Config) -> None:
        self.cfg = cfg
        self.dropouts: list[DropoutConfig] = list(cfg.sim.camera.dropouts)
        """the video cuts: the scripted ones and those added by :meth:`cut_video`"""
        sim = cfg.sim
        self.dt_s = 1.0 / sim.physics_rate_hz
        self.tick = 0
        seeds = np.random.SeedSequence(sim.seed).spawn(8)
        rngs = [np.random.default_rng(s) for s in seeds]
        self._rng_cam = rngs[0]
        vc = sim.vehicle
        self.mass_kg = vc.mass_kg if vc.mass_kg > 0 else cfg.vehicle.mass_kg
        self.vehicle = Vehicle(vc, self.mass_kg, sim.physics_rate_hz)
        self.thrust_max_n = self.vehicle.thrust_max_n
        self.hover_throttle = vc.hover_throttle
        self.hover_thrust_n = self.mass_kg * GRAVITY_MPS2
        self.terrain = self._place_terrain()
        self.wind = WindModel(sim.wind, rngs[1])
        self._imu = ImuModel(sim.sensors, rngs[2])
        self._ahrs = AhrsModel(sim.sensors, rngs[3])
        self._vel = VelocityModel(sim.sensors, rngs[4])
        self._pos = PositionModel(sim.sensors, rngs[5])
        self._bat = BatteryModel(vc.battery_cells, vc.battery_capacity_mah, vc.current_hover_a,
                                 self.hover_thrust_n, sim.sensors.battery_noise_v, rngs[6])
        # camera
        cc = sim.camera
        self.camera = load_true_camera(cfg)
        tex = TextureSpec(seed=sim.seed, base_texel_m=sim.terrain.texture.base_texel_m,
                          octaves=sim.terrain.texture.octaves, tile_px=sim.terrain.texture.tile_px,
                          contrast_std=sim.terrain.texture.contrast_std,
                          mean=sim.terrain.texture.mean)
        self.renderer = Renderer(self.camera, self.terrain, shared_texture(tex),
                                 RenderOptions(noise_std=cc.noise_std, lod_bias=cc.lod_bias),
                                 rng=rngs[7])
        self._ticks_per_frame = sim.physics_rate_hz / cc.rate_hz
        self._frame_k = 0
        self._next_capture_tick = 0
        self._pending: deque[SimFrame] = deque()
        self._last_deliver_s = -math.inf
        self.frames_captured = 0
        self.frames_dropped = 0
        n_exp = max(1, round(cc.exposure_s / self.dt_s)) if cc.exposure_s > 0 else 1
        self._poses: deque[tuple[Arr, Arr]] = deque(maxlen=n_exp + 1)
        self._last_image: NDArray[np.uint8] | None = None
        self._fault_pose: tuple[Arr, Arr] | None = None
        """the view a "stuck" camera fault keeps showing"""
        # commands, events, contact
        self._R_d: Arr | None = None
        self._thrust_cmd_n = 0.0
        self._last_cmd: VehicleCommand | None = None
        self._events = sorted((PilotEvent(e.t_s, str(e.kind.value), e.value)
                               for e in sim.pilot_events), key=lambda e: e.t_s)
        self._state = _State.LANDED
        self._skip_contact = 0
        self.collision: CollisionRecord | None = None
        self.touchdowns_s: list[float] = []
        """times the vehicle came to rest on the terrain from flight (the truth of a contact)"""
        self._contact_r = max(vc.gear_height_m, vc.arm_m) + 0.02
        a = vc.arm_m / math.sqrt(2.0)
        self._contact_pts_frd = np.array([[0.0, 0.0, vc.gear_height_m], [a, a, 0.0], [a, -a, 0.0],
                                          [-a, a, 0.0], [-a, -a, 0.0]])
        self._truth: TruthState | None = None
        self._truth_tick = -1
        self._rest_on_ground(math.radians(vc.start_yaw_deg))
        self._capture()

    # --- set-up -----------------------------------------------------------------------------------

    def _place_terrain(self) -> Terrain:
        """The profile shifted so the centre of mass at the origin rests at gear height (orthogonal
        distance) above the facet under the take-off point."""
        tc = self.cfg.sim.terrain
        t0 = Terrain.from_config(tc, z0_ned=0.0)
        pl = t0.plane_below(np.zeros(3))
        cos_a = float(pl.normal_ned[2])
        z_ground = t0.ground_z_ned(np.zeros(3))
        h_v = self.cfg.sim.vehicle.gear_height_m / cos_a
        return Terrain.from_config(tc, z0_ned=h_v - z_ground)

    def _rest_on_ground(self, yaw_rad: float) -> None:
        body = self.vehicle.body
        n = self.terrain.normal_below(body.p_ned)
        heading = np.array([math.cos(yaw_rad), math.sin(yaw_rad), 0.0])
        R = frame_from_normal_and_heading(n, heading)
        d = self.terrain.clearance(body.p_ned)
        p = body.p_ned + (d - self.cfg.sim.vehicle.gear_height_m) * n
        body.set_state(p, np.zeros(3), R, np.zeros(3))
        self._ground_normal = n
        self._ground_tilting = False
        self.vehicle.attitude.reset()

    # --- clock --------------------------------------------------------------------------------

    @property
    def t_s(self) -> float:
        return self.tick * self.dt_s

    # --- commands -----------------------------------------------------------------------------

    def set_command(self, cmd: VehicleCommand | None) -> None:
        """Attitude + thrust target of the inner loop; None = motors stopped (disarmed)."""
        if cmd is None:
            self._R_d = None
            self._thrust_cmd_n = 0.0
            self._last_cmd = None
            return
        if cmd is self._last_cmd and self._R_d is not None:
            return
        q = cmd.q_ned_frd
        thrust = float(cmd.thrust_n)
        if len(q) != 4 or not math.isfinite(thrust):
            raise ValueError(f"invalid vehicle command {cmd!r}")
        self._R_d = quat_to_rot_fast(q)  # raises ValueError for a zero or non-finite quaternion
        self._thrust_cmd_n = max(0.0, thrust)
        self._last_cmd = cmd

    # --- stepping -----------------------------------------------------------------------------

    def step(self, n: int = 1) -> None:
        """Advance ``n`` physics ticks with the current command."""
        veh = self.vehicle
        body = veh.body
        dt = self.dt_s
        keep_poses = self._poses.maxlen is not None and self._poses.maxlen > 2
        for _ in range(n):
            wind = self.wind.at(self.tick * dt, dt)
            if self._state == _State.FLYING:
                veh.step(self._R_d, self._thrust_cmd_n, wind, dt)
                self._check_contact()
            elif self._state == _State.LANDED:
                self._ground_step(wind, dt)
            else:
                veh.motors.step(0.0, dt)
            self._bat.integrate(veh.motors.thrust_n if self._R_d is not None else 0.0, dt)
            self.tick += 1
            if keep_poses:
                self._poses.append((body.p_ned.copy(), body.R_ned_frd.copy()))
            if self.tick >= self._next_capture_tick:
                self._capture()

    def _ground_step(self, wind: Arr, dt: float) -> None:
        """Resting on the terrain (drivers.sim.ground): friction, lift-off, tipping over."""
        vc = self.cfg.sim.vehicle
        g = ground_step(self.vehicle, self.terrain, self._ground_normal, self._R_d, self._thrust_cmd_n,
                        wind, vc.friction_mu, vc.gear_height_m, dt, self._ground_tilting)
        self._ground_tilting = g.tilting
        if g.lifted:
            self._state = _State.FLYING
            return
        self._ground_normal = g.normal_ned
        if g.tilt_deg >= LAND_MAX_TILT_DEG:
            self._collide(f"tipped over on the ground: tilt {g.tilt_deg:.0f} deg")

    def _collide(self, reason: str) -> None:
        body = self.vehicle.body
        p, v = body.p_ned.copy(), body.v_ned.copy()
        self.collision = CollisionRecord(self.t_s, p, v, float(np.linalg.norm(v)), reason)
        log.warning("collision at t = %.3f s: %s", self.t_s, reason)
        self._state = _State.CRASHED
        body.set_state(p, np.zeros(3), body.R_ned_frd, np.zeros(3))
        self.vehicle.motors.thrust_n = 0.0

    def _check_contact(self) -> None:
        if self._skip_contact > 0:
            self._skip_contact -= 1
            return
        body = self.vehicle.body
        p = body.p_ned
        s = self.terrain.course_s(p)
        margin = 0.5
        top_z = self.terrain.z0_ned - self.terrain.max_height_near(s, self._contact_r + margin)
        gap = top_z - float(p[2]) - self._contact_r
        if gap > 0.0:
            # no contact possible until the vehicle has moved by min(gap, margin): skip the ticks
            # that take even at |v| + 3 g of acceleration (|v| T + 15 T² < reach)
            reach = min(gap, margin)
            speed = float(np.linalg.norm(body.v_ned))
            T = (-speed + math.sqrt(speed * speed + 60.0 * reach)) / 30.0
            self._skip_contact = max(0, int(T / self.dt_s) - 1)
            return
        pts = p + self._contact_pts_frd @ body.R_ned_frd.T
        depths = [-self.terrain.height_above(q) for q in pts]
        i = int(np.argmax(depths))
        if depths[i] < 0.0:
            return
        n = self.terrain.normal_below(pts[i])
        v = body.v_ned
        v_n = float(v @ n)
        v_t = float(np.linalg.norm(v - v_n * n))
        tilt = math.degrees(math.acos(min(1.0, max(-1.0, float(body.R_ned_frd[:, 2] @ n)))))
        if (i == 0 and v_n < LAND_MAX_NORMAL_MPS and v_t < LAND_MAX_TANGENTIAL_MPS
                and tilt < LAND_MAX_TILT_DEG):
            self._state = _State.LANDED
            self.touchdowns_s.append(self.t_s)
            # feet on the facet; the motion along it goes on (friction from the next tick)
            v_along = v - v_n * n
            self._rest_on_ground(math.atan2(body.R_ned_frd[1, 0], body.R_ned_frd[0, 0]))
            body.v_ned = v_along
            return
        what = "landing gear" if i == 0 else "rotor arm"
        self._collide(f"{what} hit the terrain at {v_n:.2f} m/s into it, {v_t:.2f} m/s along it, "
                      f"tilt {tilt:.0f} deg")

    # --- camera ---------------------------------------------------------------------------------

    def warm_textures(self, max_height_m: float) -> float:
        """Build the texture levels the camera needs from the ground to ``max_height_m`` above the
        start now, before a real-time run: built on the way up, each costs the stepping thread
        hundreds of ms under load (a 1 s stall of the telemetry and video at take-off). Renders on
        its own generator, so the run is unchanged; returns the time it took (s)."""
        t0 = time.perf_counter()
        body = self.vehicle.body  # the truth, not a sensor (their noise would change the run)
        p0, R_ned_frd = np.array(body.p_ned, dtype=float), np.array(body.R_ned_frd, dtype=float)
        rng = np.random.default_rng(0)
        g = self.cfg.sim.vehicle.gear_height_m
        for h in np.geomspace(max(max_height_m, 2.0 * g), max(g, 0.02), 12):  # the lowest kept last
            p = np.array([p0[0], p0[1], p0[2] - (h - g)])
            self.renderer.render(p, R_ned_frd, rng)
        for th in threading.enumerate():
            if th.name == "texture-prefetch":
                th.join(timeout=30.0)
        return time.perf_counter() - t0

    def cut_video(self, duration_s: float) -> float:
        """A video cut from now (a scripted dropout added at run time); returns its start."""
        self.dropouts.append(DropoutConfig(t_s=float(self.t_s), duration_s=float(duration_s)))
        return float(self.t_s)

    def _dropped(self, t_s: float) -> bool:
        cc = self.cfg.sim.camera
        if any(d.t_s <= t_s < d.t_s + d.duration_s for d in self.dropouts):
            return True
        return cc.drop_prob > 0.0 and float(self._rng_cam.random()) < cc.drop_prob

    def _fault(self, t_s: float) -> str | None:
        for f in self.cfg.sim.camera.faults:
            if f.t_s <= t_s < f.t_s + f.duration_s:
                return f.kind
        return None

    def _capture(self) -> None:
        cc = self.cfg.sim.camera
        seq = self._frame_k
        self._frame_k += 1
        self._next_capture_tick = round(self._frame_k * self._ticks_per_frame)
        self.frames_captured += 1
        t = self.t_s
        jitter = float(np.clip(self._rng_cam.standard_normal(), -3.0, 3.0)) * cc.jitter_s
        if self._dropped(t):
            self.frames_dropped += 1
            return
        body = self.vehicle.body
        fault = self._fault(t)
        if fault is None or self._last_image is None:
            self._fault_pose = None
            if self._poses.maxlen and self._poses.maxlen > 2 and len(self._poses) > 1:
                poses = list(self._poses)
                idx = np.linspace(0, len(poses) - 1, cc.blur_samples).round().astype(int)
                image = self.renderer.render_exposure([poses[i] for i in idx], self._rng_cam)
            else:
                image = self.renderer.render(body.p_ned, body.R_ned_frd, self._rng_cam)
        elif fault == "freeze":
            image = self._last_image.copy()
        elif fault == "stuck":
            if self._fault_pose is None:
                self._fault_pose = (body.p_ned.copy(), body.R_ned_frd.copy())
            image = self.renderer.render(*self._fault_pose, self._rng_cam)
        else:  # black: a covered lens, the sensor's noise only
            image = np.clip(self._rng_cam.normal(8.0, 1.5, self._last_image.shape), 0, 255).astype(
                np.uint8)
        self._last_image = image
        t_del = max(t + max(0.0, cc.latency_s + jitter), self._last_deliver_s, t)
        self._last_deliver_s = t_del
        self._pending.append(SimFrame(seq, t, t_del, image, self.truth))

    def pop_frames(self) -> list[SimFrame]:
        """Frames whose delivery time has come, in order."""
        out = []
        now = self.t_s + 1e-12
        while self._pending and self._pending[0].t_deliver_s <= now:
            out.append(self._pending.popleft())
        return out

    def pop_pilot_events(self) -> list[PilotEvent]:
        out = []
        now = self.t_s + 1e-12
        while self._events and self._events[0].t_s <= now:
            out.append(self._events.pop(0))
        return out

    # --- truth and sensors --------------------------------------------------------------------

    @property
    def truth(self) -> TruthState:
        if self._truth is not None and self._truth_tick == self.tick:
            return self._truth
        body = self.vehicle.body
        p = body.p_ned.copy()
        v = body.v_ned.copy()
        terrain = self.terrain
        s = terrain.course_s(p)
        plane = terrain.plane_below(p)
        n = plane.normal_ned
        d = plane.offset_m - float(n[0] * p[0] + n[1] * p[1] + n[2] * p[2])
        landed = self._state == _State.LANDED
        crashed = self._state == _State.CRASHED
        accel = np.zeros(3) if crashed else body.accel_ned.copy()
        f = accel.copy()
        f[2] -= GRAVITY_MPS2
        R = body.R_ned_frd
        truth = TruthState(
            t_s=self.t_s, p_ned=p, v_ned=v, q_ned_frd=rot_to_quat_fast(R),
            omega_frd=body.omega_frd.copy(), accel_ned=accel,
            specific_force_frd=f @ R, thrust_n=float(self.vehicle.motors.thrust_n),
            clearance_m=d, normal_ned=n.copy(),
            w_ned=v / d if d > 1e-6 else np.zeros(3),
            height_above_terrain_m=terrain.z0_ned - terrain.height_at_s(s) - float(p[2]),
            on_ground=landed or crashed,
            landed=landed, collided=crashed, wind_ned=self.wind.current.copy(), R_ned_frd=R.copy())
        self._truth, self._truth_tick = truth, self.tick
        return truth

    def imu(self) -> ImuReading:
        tr = self.truth
        return self._imu.read(tr.t_s, tr.omega_frd, tr.specific_force_frd)

    def attitude(self) -> AttitudeReading:
        tr = self.truth
        return self._ahrs.read(tr.t_s, tr.R_ned_frd, tr.omega_frd)

    def velocity(self) -> VelocityReading:
        tr = self.truth
        return self._vel.read(tr.t_s, tr.v_ned)

    def position(self) -> PositionReading:
        tr = self.truth
        return self._pos.read(tr.t_s, tr.p_ned)

    def battery(self) -> BatteryReading:
        return self._bat.read(self.t_s)

