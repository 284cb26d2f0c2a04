"""Terrain profiles: facets, heights, clearance, normals, contact geometry."""

from __future__ import annotations

import math

import numpy as np

from drivers.sim.terrain import Segment, SegmentKind, Terrain
from groundstation.config import build_config

RAMP = Terrain.from_segments([Segment(SegmentKind.FLAT, 2.0), Segment(SegmentKind.RAMP, 10.0, 0.25),
                              Segment(SegmentKind.FLAT, 5.0)], z0_ned=0.1)
STEP = Terrain.from_segments([Segment(SegmentKind.FLAT, 1.0),
                              Segment(SegmentKind.STEP, rise_m=0.3),
                              Segment(SegmentKind.FLAT, 2.0),
                              Segment(SegmentKind.STEP, rise_m=-0.5),
                              Segment(SegmentKind.FLAT, 1.0)])


def test_ramp_profile_heights_and_normals():
    assert RAMP.height_at_s(-50.0) == 0.0 and RAMP.height_at_s(1.9) == 0.0
    assert abs(RAMP.height_at_s(6.0) - 1.0) < 1e-12
    assert abs(RAMP.height_at_s(12.0) - 2.5) < 1e-12
    assert abs(RAMP.height_at_s(100.0) - 2.5) < 1e-12  # the last segment continues
    alpha = math.atan(0.25)
    p = np.array([6.0, 3.0, 0.1 - 1.0 - 2.0])  # 2 m above the ramp surface, vertically
    assert abs(RAMP.height_above(p) - 2.0) < 1e-12
    assert abs(RAMP.clearance(p) - 2.0 * math.cos(alpha)) < 1e-12
    assert np.allclose(RAMP.normal_below(p), [math.sin(alpha), 0.0, math.cos(alpha)])
    # each facet's origin lies on the terrain surface and its plane contains the edge points
    for pl in RAMP.planes:
        assert abs(pl.distance(pl.origin_ned)) < 1e-12
        assert abs(float(pl.normal_ned @ pl.axis_u_ned)) < 1e-12


def test_texture_coordinate_is_continuous_across_edges():
    # the edge point at s = 2 has the same u on both facets
    a, b = RAMP.planes[0], RAMP.planes[1]
    X = np.array([2.0, 0.7, 0.1])
    ua = (X - a.origin_ned) @ a.axis_u_ned + a.tex_u0_m
    ub = (X - b.origin_ned) @ b.axis_u_ned + b.tex_u0_m
    assert abs(ua - ub) < 1e-12


def test_steps_up_and_down():
    assert [p.vertical for p in STEP.planes] == [False, True, False, True, False]
    assert STEP.height_at_s(0.99) == 0.0 and abs(STEP.height_at_s(1.0) - 0.3) < 1e-12
    assert abs(STEP.height_at_s(2.5) - 0.3) < 1e-12 and abs(STEP.height_at_s(3.5) + 0.2) < 1e-12
    up, down = STEP.planes[1], STEP.planes[3]
    assert np.allclose(up.normal_ned, [1, 0, 0]) and np.allclose(down.normal_ned, [-1, 0, 0])
    # the riser of the step up faces a vehicle approaching it; the step down faces away
    p = np.array([0.5, 0.0, -0.5])
    assert up.distance(p) > 0 and down.distance(p) < 0
    assert abs(STEP.max_height_near(0.8, 0.25) - 0.3) < 1e-12
    assert abs(STEP.max_height_near(3.2, 0.25) - 0.3) < 1e-12  # just before the step down
    # a point just beyond the riser, below the upper level, is inside the terrain
    assert STEP.penetration([[1.05, 0.0, -0.1], [0.5, 0.0, -1.0]]) > 0.19


def test_course_direction_rotates_the_profile():
    t = Terrain.from_segments([Segment(SegmentKind.FLAT, 1.0), Segment(SegmentKind.RAMP, 5.0, 0.5)],
                              course_deg=90.0)
    assert abs(t.height_at_s(3.0) - 1.0) < 1e-12
    p_east = np.array([0.0, 3.0, -2.0])
    assert abs(t.height_above(p_east) - 1.0) < 1e-12
    assert abs(t.height_above(np.array([3.0, 0.0, -2.0])) - 2.0) < 1e-12


def test_terrain_from_config_in_percent_and_degrees():
    cfg = build_config({"sim": {"terrain": {"start_s_m": 1.0, "segments": [
        {"kind": "flat", "length_m": 3.0}, {"kind": "ramp", "slope_deg": 14.0, "length_m": 4.0},
        {"kind": "step", "height_m": 0.2}]}}})
    t = Terrain.from_config(cfg.sim.terrain)
    # the take-off point (s = 0) is 1 m into the first segment; the ramp starts at s = 2
    assert t.height_at_s(1.99) == 0.0
    assert abs(t.height_at_s(4.0) - 2.0 * math.tan(math.radians(14.0))) < 1e-12
    assert abs(t.height_at_s(6.5) - (4.0 * math.tan(math.radians(14.0)) + 0.2)) < 1e-12
