"""3D scene (NED, up = −z): terrain, vehicle pose and trail, estimated normal and window cone,
camera frustum, and the simulator's truth alongside.

Everything lives in the NED world of the vehicle's local position (the simulator's world frame has
the same origin: the centre of mass at the start). The true terrain comes with the snapshot
(``AppSnapshot.terrain``, placed by the simulation's truth source); without truth (a real vehicle)
only the estimated plane under the vehicle is drawn.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import viser

from groundstation.config import Config
from groundstation.config.sections import SlopeMode
from groundstation.core.frames import E3, normalize, rot_to_quat
from groundstation.flight.snapshot import AppSnapshot
from groundstation.ports import TerrainFacet

log = logging.getLogger(__name__)

EST_RGB = (25, 113, 194)
TRUTH_RGB = (47, 158, 68)
CONE_RGB = (240, 140, 0)
N_RIM = 24


def _vec3(v: Any) -> tuple[float, float, float]:
    return float(v[0]), float(v[1]), float(v[2])


def _quat(q: Any) -> tuple[float, float, float, float]:
    return float(q[0]), float(q[1]), float(q[2]), float(q[3])


def plane_quad(pl: TerrainFacet, u_lo: float, u_hi: float, half_width_m: float) -> np.ndarray:
    """(4, 3) corners of a facet clipped to [u_lo, u_hi] along its profile axis."""
    corners = []
    for u, v in (
        (u_lo, -half_width_m),
        (u_hi, -half_width_m),
        (u_hi, half_width_m),
        (u_lo, half_width_m),
    ):
        corners.append(pl.origin_ned + u * pl.axis_u_ned + v * pl.axis_v_ned)
    return np.array(corners)


def terrain_mesh(
    terrain: Sequence[TerrainFacet], extent_m: float, half_width_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and faces of the facets within ``extent_m`` of the start along the course."""
    verts: list[np.ndarray] = []
    faces: list[list[int]] = []
    for pl in terrain:
        u_lo = max(pl.u_min_m, -extent_m)
        u_hi = min(pl.u_max_m, extent_m + (0.0 if math.isinf(pl.u_min_m) else pl.u_min_m))
        if pl.vertical:
            u_lo, u_hi = pl.u_min_m, pl.u_max_m
        if not u_hi > u_lo:
            continue
        k = len(verts) * 4
        verts.append(plane_quad(pl, u_lo, u_hi, half_width_m))
        faces += [[k, k + 1, k + 2], [k, k + 2, k + 3]]
    if not verts:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int32)
    return np.concatenate(verts).astype(np.float32), np.array(faces, dtype=np.int32)


def terrain_lines(
    terrain: Sequence[TerrainFacet], extent_m: float, half_width_m: float, spacing_m: float = 1.0
) -> np.ndarray:
    """(N, 2, 3) grid lines on the facets: depth cues on the untextured surface."""
    segs: list[np.ndarray] = []
    for pl in terrain:
        u_lo = pl.u_min_m if pl.vertical else max(pl.u_min_m, -extent_m)
        u_hi = pl.u_max_m if pl.vertical else min(pl.u_max_m, extent_m)
        if not u_hi > u_lo:
            continue
        o = pl.origin_ned - 0.01 * pl.normal_ned  # 1 cm above the surface
        au, av = pl.axis_u_ned, pl.axis_v_ned
        w = half_width_m
        for u in np.arange(np.ceil(u_lo / spacing_m) * spacing_m, u_hi + 1e-9, spacing_m):
            segs.append(np.array([o + u * au - w * av, o + u * au + w * av]))
        for v in np.arange(-w, w + 1e-9, spacing_m):
            segs.append(np.array([o + u_lo * au + v * av, o + u_hi * au + v * av]))
    return np.array(segs, dtype=np.float32).reshape(-1, 2, 3)


def cone_segments(apex: np.ndarray, axis: np.ndarray, d_m: float, theta0_rad: float) -> np.ndarray:
    """(2 N_RIM, 2, 3) segments of the window cone: rays to the plane at distance d, and its rim."""
    a = normalize(axis)
    ref = np.array([1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    b1 = normalize(np.cross(a, ref))
    b2 = np.cross(a, b1)
    phi = np.linspace(0.0, 2.0 * np.pi, N_RIM, endpoint=False)
    r = d_m * math.tan(theta0_rad)
    rim = apex + d_m * a + r * (np.cos(phi)[:, None] * b1 + np.sin(phi)[:, None] * b2)
    rays = np.stack([np.repeat(apex[None], N_RIM, axis=0), rim], axis=1)
    ring = np.stack([rim, np.roll(rim, -1, axis=0)], axis=1)
    return np.concatenate([rays[::3], ring]).astype(np.float32)


class Trail:
    """Last positions, at least ``spacing_m`` apart."""

    def __init__(self, n: int, spacing_m: float) -> None:
        self.pts = np.zeros((n, 3))
        self.k = 0
        self.spacing_m = spacing_m
        self.changed = False

    def add(self, p: np.ndarray) -> None:
        if not np.all(np.isfinite(p)):
            return
        if self.k and np.linalg.norm(p - self.pts[(self.k - 1) % len(self.pts)]) < self.spacing_m:
            return
        self.pts[self.k % len(self.pts)] = p
        self.k += 1
        self.changed = True

    def segments(self) -> np.ndarray:
        n = min(self.k, len(self.pts))
        if self.k <= len(self.pts):
            p = self.pts[:n]
        else:
            i = self.k % len(self.pts)
            p = np.concatenate([self.pts[i:], self.pts[:i]])
        self.changed = False
        return np.stack([p[:-1], p[1:]], axis=1).astype(np.float32)


class Scene:
    """The shared 3D scene and its per-snapshot update (cheap: a few pose assignments)."""

    def __init__(
        self,
        server: viser.ViserServer,
        cfg: Config,
        *,
        trail_points: int,
        trail_spacing_m: float,
        extent_m: float,
        width_m: float,
    ) -> None:
        self.cfg = cfg
        self.sc = server.scene
        self.extent_m = extent_m
        self.half_width_m = width_m / 2.0
        self.theta0_rad = math.radians(cfg.window.theta0_deg)
        sc = self.sc
        sc.set_up_direction("-z")
        # cheap to render (software WebGL in headless browsers): no environment map, no shadows
        sc.configure_environment_map(None)
        sc.configure_default_lights(True, cast_shadow=False)
        self.grid = sc.add_grid(
            "/grid",
            width=2 * extent_m,
            height=2 * extent_m,
            plane="xy",
            cell_size=1.0,
            section_size=5.0,
            shadow_opacity=0.0,
        )
        self.vehicle = sc.add_frame("/vehicle", axes_length=0.25, axes_radius=0.012)
        sc.add_box(
            "/vehicle/body",
            color=(60, 60, 60),
            dimensions=(0.28, 0.28, 0.06),
            cast_shadow=False,
            receive_shadow=False,
        )
        cam = cfg.camera.model_at()
        vfov = 2.0 * math.atan(cam.height_px / 2.0 / cam.fy)
        sc.add_camera_frustum(
            "/vehicle/camera",
            fov=vfov,
            aspect=cam.width_px / cam.height_px,
            scale=0.25,
            thickness=0.008,
            color=EST_RGB,
            wxyz=rot_to_quat(cam.R_frd_cam),
            cast_shadow=False,
            receive_shadow=False,
        )
        empty = np.zeros((1, 2, 3), dtype=np.float32)
        # estimate visuals hang under an anchor that follows the vehicle (a cheap pose update at
        # the fast rate); their geometry, relative to it in NED axes, changes at the slow rate
        self.anchor = sc.add_frame("/estimate", show_axes=False)
        self.normal = sc.add_line_segments("/estimate/normal", empty, EST_RGB, thickness=0.03)
        self.cone = sc.add_line_segments("/estimate/cone", empty, CONE_RGB, thickness=0.012)
        self.est_plane = sc.add_mesh_simple(
            "/estimate/plane",
            np.zeros((4, 3), dtype=np.float32),
            np.array([[0, 1, 2], [0, 2, 3]]),
            color=EST_RGB,
            opacity=0.35,
            side="double",
            visible=False,
            cast_shadow=False,
            receive_shadow=False,
        )
        self.trail = Trail(trail_points, trail_spacing_m)
        self.trail_h = sc.add_line_segments("/trail/estimate", empty, EST_RGB, thickness=0.02)
        self.truth_trail = Trail(trail_points, trail_spacing_m)
        self.truth_trail_h: Any = None
        self.truth_vehicle: Any = None
        self.truth_normal: Any = None
        self.terrain_drawn = False
        self._estimate_shown = False
        self.updates = 0
        server.initial_camera.position = (-2.2, -2.6, -2.2)
        server.initial_camera.look_at = (1.0, 0.0, -0.6)

    def _setup_truth(self, terrain: Sequence[TerrainFacet]) -> None:
        sc = self.sc
        if terrain:
            v, f = terrain_mesh(terrain, self.extent_m, self.half_width_m)
            lines = terrain_lines(terrain, self.extent_m, self.half_width_m)
            if len(lines):
                sc.add_line_segments("/terrain_lines", lines, (120, 100, 80), thickness=0.01)
            if len(f):
                sc.add_mesh_simple(
                    "/terrain",
                    v,
                    f,
                    color=(170, 150, 120),
                    side="double",
                    flat_shading=True,
                    cast_shadow=False,
                    receive_shadow=False,
                )
                self.grid.visible = False
        self.truth_vehicle = sc.add_frame(
            "/truth", axes_length=0.18, axes_radius=0.008, origin_color=TRUTH_RGB
        )
        empty = np.zeros((1, 2, 3), dtype=np.float32)
        self.truth_anchor = sc.add_frame("/truth_anchor", show_axes=False)
        self.truth_normal = sc.add_line_segments(
            "/truth_anchor/normal", empty, TRUTH_RGB, thickness=0.02
        )
        self.truth_trail_h = sc.add_line_segments("/trail/truth", empty, TRUTH_RGB, thickness=0.015)
        self.terrain_drawn = True

    def update(self, s: AppSnapshot, *, slow: bool = True) -> None:
        """Poses every call; with ``slow``, also the geometry (normal, cone, plane, trails).

        Pose updates are cheap for the browser; geometry updates make it rebuild buffers, which on
        software WebGL costs enough to delay clicks, hence the two rates.
        """
        p = s.position_ned
        truth = s.truth
        if truth is not None and not self.terrain_drawn:
            self._setup_truth(s.terrain)
        if p is not None:
            pos = _vec3(p)
            self.vehicle.position = pos
            self.anchor.position = pos
            self.trail.add(np.asarray(p, dtype=float))
        if s.attitude_q is not None:
            self.vehicle.wxyz = _quat(s.attitude_q)
        if truth is not None and self.truth_vehicle is not None:
            tp = np.asarray(truth.p_ned, dtype=float)
            self.truth_vehicle.position = _vec3(tp)
            self.truth_vehicle.wxyz = _quat(truth.q_ned_frd)
            self.truth_anchor.position = _vec3(tp)
            self.truth_trail.add(tp)
        if slow:
            self._update_geometry(s)
        self.updates += 1

    def _update_geometry(self, s: AppSnapshot) -> None:
        e = s.estimate
        zero = np.zeros(3)
        shown = (e is not None and e.valid and s.position_ned is not None and math.isfinite(e.d_m)
                 and e.d_m > 0)
        if not shown and self._estimate_shown:  # not valid: no normal, cone or plane drawn
            self.normal.points = self.cone.points = np.zeros((1, 2, 3), dtype=np.float32)
            self.est_plane.visible = False
        self._estimate_shown = shown
        if shown and e is not None:
            n = normalize(e.normal_ned) if np.linalg.norm(e.normal_ned) > 1e-9 else E3
            self.normal.points = np.array([[zero, e.d_m * n]], dtype=np.float32)
            axis = self._window_axis(n)
            c = float(axis @ n)
            reach = e.d_m / c if c > 0.3 else e.d_m  # along the axis to the estimated plane
            self.cone.points = cone_segments(zero, axis, reach, self.theta0_rad)
            self._place_plane(zero, n, e.d_m)
        truth = s.truth
        if truth is not None and self.truth_normal is not None:
            tn = np.asarray(truth.normal_ned, dtype=float)
            self.truth_normal.points = np.array(
                [[zero, float(truth.clearance_m) * tn]], dtype=np.float32
            )
        if self.trail.changed:
            self.trail_h.points = self.trail.segments()
        if self.truth_trail_h is not None and self.truth_trail.changed:
            self.truth_trail_h.points = self.truth_trail.segments()

    def _window_axis(self, n_est: np.ndarray) -> np.ndarray:
        """Axis of the observation window: the inertial vertical (R_t = I, the front-end's default),
        or the estimated normal when the law uses the estimated slope."""
        return E3 if self.cfg.control.slope_mode is SlopeMode.IDENTITY else n_est

    def _place_plane(self, apex: np.ndarray, n: np.ndarray, d_m: float) -> None:
        foot = apex + d_m * n
        ref = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        a = normalize(np.cross(n, ref))
        b = np.cross(n, a)
        r = max(0.5, 1.5 * d_m * math.tan(self.theta0_rad))
        v = np.array(
            [foot + r * (sa * a + sb * b) for sa, sb in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
        )
        self.est_plane.vertices = v.astype(np.float32)
        self.est_plane.visible = True
