"""Terrain: a 2-D profile of planar segments (flat, ramp, step) extruded across a course direction.

World frame: NED with its origin at the vehicle's centre of mass at the start (the take-off
point), so the ground under the start lies about a landing-gear height below, at ``z > 0``. The
profile runs along the unit horizontal ``course`` direction; ``s = <course, p>`` is the course
coordinate and the terrain height ``h(s)`` (up positive) is piecewise linear. Every facet is a
:class:`Plane`: a bounded plane with a world-fixed texture parametrisation ``(u, v)`` in metres:
``u`` runs along the profile (arc length, continuous across edges, so the texture is seamless) and
``v`` across it.

Normals point INTO the terrain (down-ish, the paper's eta'); the orthogonal distance from a point
p on the free side is ``d = offset - <normal, p> > 0``.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from groundstation.config.sim import SegmentKind, TerrainConfig
from groundstation.core.frames import E3

Arr = NDArray[np.float64]
Point = Arr | Sequence[float]
"""a point in NED (m): an array or a tuple, indexed as plain floats"""


@dataclass(frozen=True, slots=True)
class Segment:
    """One piece of the profile. ``run_m`` is the horizontal length (ignored by a step); a ramp
    rises by ``slope`` (tan of its angle; negative descends) per metre of run; a step rises by
    ``rise_m`` (negative = a step down) over zero run."""

    kind: SegmentKind
    run_m: float = 0.0
    slope: float = 0.0
    rise_m: float = 0.0

    def __post_init__(self) -> None:
        if not all(math.isfinite(x) for x in (self.run_m, self.slope, self.rise_m)):
            raise ValueError(f"segment values must be finite: {self}")
        if self.kind is not SegmentKind.STEP and self.run_m < 0.0:
            raise ValueError(f"segment run must be >= 0, got {self.run_m}")


@dataclass(frozen=True, slots=True, eq=False)
class Plane:
    """A bounded planar facet: ``{X : <normal, X> = offset, u_min <= u <= u_max}``.

    ``X = origin + u axis_u + v axis_v``; the texture coordinate is ``(tex_u0 + u, v)`` metres.
    """

    normal_ned: Arr
    """(3,) unit normal pointing into the terrain"""
    origin_ned: Arr
    """(3,) point of the plane at u = v = 0"""
    axis_u_ned: Arr
    """(3,) unit, in-plane, along the profile (up for a riser of a step up)"""
    axis_v_ned: Arr
    """(3,) unit, in-plane, across the profile (course-right, horizontal)"""
    u_min_m: float
    u_max_m: float
    tex_u0_m: float = 0.0
    horizontal_run: tuple[float, float] = (-math.inf, math.inf)
    """course-coordinate interval [s0, s1] covered (empty, s0 == s1, for a vertical riser)"""

    offset_m: float = field(init=False, default=0.0)
    """``<normal, origin>``: the plane is ``<normal, X> = offset_m``"""

    def __post_init__(self) -> None:
        object.__setattr__(self, "offset_m", float(self.normal_ned @ self.origin_ned))

    @property
    def vertical(self) -> bool:
        return abs(float(self.normal_ned[2])) < 1e-9

    def distance(self, p_ned: ArrayLike) -> float:
        """Signed orthogonal distance d from p to the (unbounded) plane; > 0 on the free side."""
        return self.offset_m - float(self.normal_ned @ np.asarray(p_ned, dtype=float))


@dataclass(frozen=True, eq=False)
class Terrain:
    """The planar facets of a profile, and the geometric queries of the simulator."""

    planes: tuple[Plane, ...]
    course_ned: Arr
    """(3,) unit horizontal direction of the profile"""
    z0_ned: float
    """NED z of the ground at s = 0"""
    breaks_s: tuple[float, ...]
    """course coordinate where each non-vertical plane starts (ascending; first = -inf)"""

    # derived in __post_init__, plain floats for the per-tick queries
    _ground: list[Plane] = field(init=False, repr=False)
    _breaks: list[float] = field(init=False, repr=False)
    _lines: list[tuple[float, float]] = field(init=False, repr=False)
    """(a, b) of each ground facet: height h(s) = a + b s"""
    _cxy: tuple[float, float] = field(init=False, repr=False)

    @staticmethod
    def from_segments(segments: Sequence[Segment], *, course_deg: float = 0.0,
                      z0_ned: float = 0.0, start_s_m: float = 0.0) -> Terrain:
        """Facets of a profile starting at course coordinate ``-start_s_m``, ground at ``z0_ned``.

        The first facet extends backwards without end, the last forwards without end.
        """
        c = math.radians(course_deg)
        course = np.array([math.cos(c), math.sin(c), 0.0])
        lateral = np.array([-math.sin(c), math.cos(c), 0.0])  # course-right, horizontal
        segs = [s for s in segments if not (s.kind is SegmentKind.STEP and s.rise_m == 0.0)]
        if not segs or segs[-1].kind is SegmentKind.STEP:  # a step leads onto a flat level
            segs = [*segs, Segment(SegmentKind.FLAT, 1.0)]
        if segs[0].kind is SegmentKind.STEP:
            segs = [Segment(SegmentKind.FLAT, 0.0), *segs]
        planes: list[Plane] = []
        s = -start_s_m
        h = 0.0  # height above the start ground
        arc = 0.0
        n_ground = sum(1 for x in segs if x.kind is not SegmentKind.STEP)
        seen_ground = 0
        for seg in segs:
            if seg.kind is SegmentKind.STEP:
                up = math.copysign(1.0, seg.rise_m)
                origin = s * course + (z0_ned - h) * E3
                # riser of a step up faces back (normal +course); of a step down, forward
                planes.append(Plane(up * course, origin, -up * E3, lateral, 0.0, abs(seg.rise_m),
                                    arc, (s, s)))
                h += seg.rise_m
                arc += abs(seg.rise_m)
                continue
            slope = 0.0 if seg.kind is SegmentKind.FLAT else seg.slope
            alpha = math.atan(slope)
            axis_u = math.cos(alpha) * course - math.sin(alpha) * E3
            normal = math.sin(alpha) * course + math.cos(alpha) * E3
            origin = s * course + (z0_ned - h) * E3
            length = seg.run_m / math.cos(alpha)
            first = seen_ground == 0
            last = seen_ground == n_ground - 1
            seen_ground += 1
            u_min = -math.inf if first else 0.0
            u_max = math.inf if last else length
            s1 = math.inf if last else s + seg.run_m
            planes.append(Plane(normal, origin, axis_u, lateral, u_min, u_max, arc,
                                (-math.inf if first else s, s1)))
            s += seg.run_m
            h += slope * seg.run_m
            arc += length
        breaks = tuple(p.horizontal_run[0] for p in planes if not p.vertical)
        return Terrain(tuple(planes), course, z0_ned, breaks)

    @staticmethod
    def from_config(cfg: TerrainConfig, *, z0_ned: float = 0.0) -> Terrain:
        segs = [Segment(sc.kind, sc.length_m, sc.slope, sc.height_m) for sc in cfg.segments]
        return Terrain.from_segments(segs, course_deg=cfg.course_deg, z0_ned=z0_ned,
                                     start_s_m=cfg.start_s_m)

    @staticmethod
    def flat(z_ground_ned: float = 0.0) -> Terrain:
        return Terrain.from_segments([Segment(SegmentKind.FLAT, 1.0)], z0_ned=z_ground_ned)

    # --- queries (plain floats: called every physics tick) -----------------------------------

    def __post_init__(self) -> None:
        ground = [p for p in self.planes if not p.vertical]
        cx, cy = float(self.course_ned[0]), float(self.course_ned[1])
        lines: list[tuple[float, float]] = []
        for p in ground:
            nz = float(p.normal_ned[2])
            nc = float(p.normal_ned @ self.course_ned)
            lines.append((self.z0_ned - p.offset_m / nz, nc / nz))  # h(s) = a + b s
        object.__setattr__(self, "_ground", ground)
        object.__setattr__(self, "_breaks", [float(b) for b in self.breaks_s])
        object.__setattr__(self, "_lines", lines)
        object.__setattr__(self, "_cxy", (cx, cy))

    def _index(self, s_m: float) -> int:
        return max(bisect.bisect_right(self._breaks, s_m) - 1, 0)

    def course_s(self, p_ned: Point) -> float:
        cx, cy = self._cxy
        return cx * float(p_ned[0]) + cy * float(p_ned[1])

    def plane_below(self, p_ned: Point) -> Plane:
        """The non-vertical facet whose horizontal run contains the vehicle's course coordinate."""
        return self._ground[self._index(self.course_s(p_ned))]

    def height_at_s(self, s_m: float) -> float:
        """Terrain height (up positive, relative to the start ground) at course coordinate s.
        On a step edge, the upper level."""
        a, b = self._lines[self._index(s_m)]
        return a + b * s_m

    def ground_z_ned(self, p_ned: Point) -> float:
        """NED z of the terrain surface vertically below (or above) p."""
        return self.z0_ned - self.height_at_s(self.course_s(p_ned))

    def height_above(self, p_ned: Point) -> float:
        """Vertical distance from p down to the terrain surface (negative: p is below it)."""
        return self.ground_z_ned(p_ned) - float(p_ned[2])

    def clearance(self, p_ned: Point) -> float:
        """Orthogonal distance d from p to the plane of the facet below it (paper's d)."""
        return self.plane_below(p_ned).distance(p_ned)

    def normal_below(self, p_ned: Point) -> Arr:
        """Unit normal eta' (into the terrain) of the facet below p."""
        return self.plane_below(p_ned).normal_ned.copy()

    def max_height_near(self, s_m: float, radius_m: float) -> float:
        """Highest terrain (up positive, from the start ground) within ``radius_m`` of course
        coordinate s (the profile is piecewise linear: the ends and the breaks in between)."""
        cands = [s_m - radius_m, s_m + radius_m]
        for p in self.planes:
            b = p.horizontal_run[0]
            if s_m - radius_m < b < s_m + radius_m:
                cands += [b, b - 1e-9]
        return max(self.height_at_s(c) for c in cands)

    def penetration(self, points_ned: ArrayLike) -> float:
        """Largest depth (m) of the given points below the terrain surface (<= 0: all above)."""
        P = np.atleast_2d(np.asarray(points_ned, dtype=float))
        return max(-self.height_above(q) for q in P)
