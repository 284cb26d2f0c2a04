"""Simulator benchmark: renderer time per frame and stepping speed in multiples of real time.

Targets (issue 3): renderer <= 1 ms per 320x240 frame and <= 2 ms per 640x480 frame on one core;
the simulator (physics + sensors + render, no ground station) >= 20x real time at 320x240.

Run: .venv/bin/python benchmarks/bench_sim.py [--frames N] [--seconds S]
Medians over many frames; OpenCV limited to one thread. Numbers on a loaded machine are noisy:
compare against a baseline run side by side.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from drivers.sim.render import Renderer, RenderOptions  # noqa: E402
from drivers.sim.terrain import Segment, SegmentKind, Terrain  # noqa: E402
from drivers.sim.texture import Texture, TextureSpec  # noqa: E402
from drivers.sim.world import VehicleCommand, World  # noqa: E402
from groundstation.config import load_scenario  # noqa: E402
from groundstation.core.camera import CameraKind, CameraModel, pinhole_from_fov  # noqa: E402
from groundstation.core.frames import euler_to_rot  # noqa: E402

RAMP = Terrain.from_segments([Segment(SegmentKind.FLAT, 2.0),
                              Segment(SegmentKind.RAMP, 40.0, 0.25)],
                             z0_ned=0.08)


def _poses(n: int, x0: float, x1: float, height_m: float, rng: np.random.Generator):
    for k in range(n):
        x = x0 + (x1 - x0) * k / max(n - 1, 1)
        p = np.array([x, 0.05 * math.sin(k / 7), 0.08 - height_m + 0.02 * math.sin(k / 11)])
        R = euler_to_rot(*(rng.normal(0, 0.03, 3)))
        yield p, R


def bench_render(cam: CameraModel, terrain: Terrain, texture: Texture, n: int, x0: float, x1: float,
                 height_m: float, noise: float = 0.0, blend: bool = True) -> tuple[float, float]:
    """(median wall ms, median thread-CPU ms) per frame over a flight past the terrain."""
    r = Renderer(cam, terrain, texture, RenderOptions(noise_std=noise, blend_levels=blend))
    poses = list(_poses(n, x0, x1, height_m, np.random.default_rng(0)))
    for p, R in poses[:10]:  # warm the texture levels
        r.render(p, R)
    times = []
    cpu = []
    for p, R in poses:
        c = time.thread_time()
        t = time.perf_counter()
        r.render(p, R)
        times.append(time.perf_counter() - t)
        cpu.append(time.thread_time() - c)
    return statistics.median(times) * 1e3, statistics.median(cpu) * 1e3


def bench_world(seconds: float, scenario: str = "paper-experiment") -> tuple[float, int]:
    """Sim seconds per wall second: the vehicle flies the terrain at 0.3 m/s, 1 m up, with a
    simple height-hold on the true state; sensors read at the autopilot's rates."""
    w = World(load_scenario(scenario))
    body = w.vehicle.body
    body.set_state([0.0, 0.0, w.terrain.ground_z_ned(np.zeros(3)) - 1.0], [0.3, 0.0, 0.0],
                   np.eye(3), np.zeros(3))
    w.vehicle.motors.thrust_n = w.hover_thrust_n
    w._state = 0  # flying (bypass take-off)
    level = np.array([1.0, 0.0, 0.0, 0.0])
    w.set_command(VehicleCommand(level, w.hover_thrust_n))
    w.step(40)
    w.pop_frames()
    n_ticks = int(seconds / w.dt_s)
    frames = 0
    c0 = time.process_time()
    t0 = time.perf_counter()
    for k in range(0, n_ticks, 4):  # a 100 Hz "autopilot" loop
        tr = w.truth
        h_err = tr.height_above_terrain_m - 1.0
        thrust = w.hover_thrust_n * (1.0 + 0.8 * h_err + 0.6 * tr.v_ned[2])
        w.set_command(VehicleCommand(level, max(thrust, 0.0)))
        w.step(4)
        if k % 24 == 0:  # ~15-17 Hz IMU path, attitude, velocity
            w.imu()
            w.attitude()
            w.velocity()
        if k % 400 == 0:
            w.battery()
            w.position()
        frames += len(w.pop_frames())
    wall = time.perf_counter() - t0
    cpu = time.process_time() - c0
    assert w.collision is None, w.collision
    return (n_ticks * w.dt_s) / wall, (n_ticks * w.dt_s) / cpu, frames


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=400)
    ap.add_argument("--seconds", type=float, default=20.0)
    args = ap.parse_args()
    cv2.setNumThreads(1)
    tex = Texture(TextureSpec(seed=1))
    rows = []
    for w, h in ((320, 240), (640, 480)):
        cam = pinhole_from_fov(w, h, 70.0)
        target = 1.0 if w == 320 else 2.0
        med, cpu = bench_render(cam, Terrain.flat(0.08), tex, args.frames, 0.0, 3.0, 1.0)
        rows.append((f"render {w}x{h} flat (1 warp pair)", med, cpu, f"<= {target:.0f} ms"))
        med, cpu = bench_render(cam, Terrain.flat(0.08), tex, args.frames, 0.0, 3.0, 1.0, noise=2.0)
        rows.append((f"render {w}x{h} flat + noise", med, cpu, f"<= {target:.0f} ms"))
        med, cpu = bench_render(cam, Terrain.flat(0.08), tex, args.frames, 0.0, 3.0, 1.0,
                                blend=False)
        rows.append((f"render {w}x{h} flat, blend_levels=False", med, cpu, "(info)"))
        med, cpu = bench_render(cam, RAMP, tex, args.frames, 1.0, 3.0, 1.0)
        rows.append((f"render {w}x{h} ramp edge in view", med, cpu, "(info)"))
    fe = CameraModel(CameraKind.FISHEYE, 320, 240, 114.0, 114.0, 159.5, 119.5, (0.02, -0.004, 0, 0))
    med, cpu = bench_render(fe, Terrain.flat(0.08), tex, args.frames // 2, 0.0, 3.0, 1.0)
    rows.append(("render 320x240 fisheye (per-pixel LOD)", med, cpu, "(info)"))
    print(f"{'case':44s} {'median ms':>10s} {'CPU ms':>8s}  target")
    for name, med, cpu, target in rows:
        print(f"{name:44s} {med:10.3f} {cpu:8.3f}  {target}")
    speed, speed_cpu, frames = bench_world(args.seconds)
    print(f"{'world step 320x240 (physics+sensors+render)':44s} {speed:9.1f}x real time "
          f"(wall clock; {speed_cpu:.1f}x per CPU second; {frames} frames in "
          f"{args.seconds:.0f} sim s)  target >= 20x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
