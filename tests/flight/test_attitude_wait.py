"""A frame whose capture time the attitude has not reached yet waits for it, bounded (issue 14
§6): VisionChain.attitude_pending, pure (times passed in)."""

from __future__ import annotations

import numpy as np

from groundstation.config import load_config
from groundstation.core.types import AttitudeSample
from groundstation.flight.vision import VisionChain
from groundstation.ports import VideoFrame

LEVEL = np.array([1.0, 0.0, 0.0, 0.0])


def _chain(overrides: list[str] | None = None) -> VisionChain:
    return VisionChain(load_config(overrides=overrides or ["video.latency_online=false"]))


def _attitude_until(v: VisionChain, t_end: float, t0: float = 10.0) -> None:
    for t in np.arange(t0, t_end + 1e-9, 1.0 / 15.0):
        v.add_attitude(AttitudeSample(float(t), float(t) + 0.3, LEVEL, np.zeros(3)))


def _frame(t_recv: float) -> VideoFrame:
    return VideoFrame(seq=1, t_recv_s=t_recv, image=np.zeros((8, 8), np.uint8))


def test_a_frame_waits_for_the_attitude_that_comes_late_then_goes():
    v = _chain()
    _attitude_until(v, 11.0)  # measured until 11.0, delivered 0.3 s late
    lat = v.latency_s
    late = _frame(11.0 + 0.2 + lat)  # captured at 11.2: beyond the 0.12 s the history extrapolates
    assert v.history.R_ned_frd(11.2) is None  # it would go no_attitude
    assert v.attitude_pending(late, late.t_recv_s)
    _attitude_until(v, 11.25, t0=11.0 + 1.0 / 15.0)  # the attitude covering it arrives
    assert not v.attitude_pending(late, late.t_recv_s + 0.1)
    assert v.history.R_ned_frd(11.2) is not None


def test_a_timely_frame_never_waits_and_none_waits_beyond_the_bound():
    v = _chain()
    _attitude_until(v, 11.0)
    lat = v.latency_s
    assert not v.attitude_pending(_frame(11.1 + lat), 11.1 + lat)  # within the extrapolation
    late = _frame(11.3 + lat)
    assert v.attitude_pending(late, late.t_recv_s + 0.49)
    assert not v.attitude_pending(late, late.t_recv_s + 0.5)  # video.attitude_wait_s: it goes
    off = _chain(["video.latency_online=false", "video.attitude_wait_s=0"])
    _attitude_until(off, 11.0)
    assert not off.attitude_pending(late, late.t_recv_s)  # waiting switched off
    assert not _chain().attitude_pending(late, late.t_recv_s)  # no attitude at all: nothing to wait for


def test_the_frame_clock_peek_takes_nothing_in():
    """The wait decides on the capture time the frame will be measured at (de-jittered), without
    taking the frame into the frame clock before its turn."""
    v = _chain()
    fc = v.frame_clock
    for k in range(20):
        fc.smooth(k, 5.0 + 0.04 * k + (0.01 if k % 2 else 0.0))
    state = (list(fc._k), list(fc._t), fc.period_s)
    t = fc.peek(20, 5.0 + 0.04 * 20 + 0.03)
    assert (list(fc._k), list(fc._t), fc.period_s) == state
    assert fc.smooth(20, 5.0 + 0.04 * 20 + 0.03) == t
