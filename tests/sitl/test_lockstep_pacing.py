"""Frame-count bookkeeping (step, resend, gap, restart) and the wall-clock pacer (fake clock)."""

from __future__ import annotations

import pytest

from drivers.sitl.lockstep import FrameKind, Lockstep
from drivers.sitl.pacing import Pacer, RealtimeMeter


def test_consecutive_frames_step():
    ls = Lockstep()
    assert [ls.classify(n) for n in (0, 1, 2, 3)] == [FrameKind.STEP] * 4
    assert ls.counters.steps == 4 and ls.last_frame == 3


def test_first_frame_may_be_anything():
    ls = Lockstep()
    assert ls.classify(5000) is FrameKind.STEP


def test_same_frame_again_is_a_resend_and_does_not_advance():
    ls = Lockstep()
    ls.classify(10)
    assert ls.classify(10) is FrameKind.RESEND
    assert ls.classify(10) is FrameKind.RESEND
    assert ls.classify(11) is FrameKind.STEP
    assert ls.counters.resends == 2 and ls.counters.steps == 2


def test_jump_forward_is_a_gap_counted():
    ls = Lockstep()
    ls.classify(1)
    assert ls.classify(5) is FrameKind.GAP
    assert ls.counters.gaps == 1 and ls.counters.frames_missed == 3
    assert ls.classify(6) is FrameKind.STEP


def test_smaller_count_is_a_restart():
    ls = Lockstep()
    for n in range(100, 110):
        ls.classify(n)
    assert ls.classify(0) is FrameKind.RESTART
    assert ls.counters.restarts == 1 and ls.last_frame == 0
    assert ls.classify(1) is FrameKind.STEP


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_pacer_holds_replies_to_the_wall_clock():
    clk = FakeClock()
    p = Pacer(clock=clk)
    assert p.delay(0.0) == 0.0  # the first reply sets the epoch
    assert p.wall_time_of(0.5) == pytest.approx(100.5)
    assert p.delay(0.001) == 0.0  # 1 ms ahead: below min_sleep, send now
    assert p.delay(0.010) == pytest.approx(0.010)
    clk.t += 0.010
    assert p.delay(0.010) == 0.0 and p.lag_s == 0.0


def test_pacer_catches_up_a_stall_in_full():
    clk = FakeClock()
    p = Pacer(clock=clk, max_lag_s=2.0)
    p.delay(0.0)
    clk.t += 1.5  # a 1.5 s stall: the physics is 1.5 s behind
    assert p.delay(0.001) == 0.0 and p.lag_s == pytest.approx(1.499)
    assert p.slips == 0
    # catching up: still no waiting until the simulated time reaches the wall clock
    assert p.delay(1.4) == 0.0
    assert p.delay(1.6) == pytest.approx(0.1)
    assert p.wall_time_of(1.6) == pytest.approx(101.6)  # the epoch did not move


def test_pacer_gives_up_a_long_lag_and_counts_it():
    clk = FakeClock()
    p = Pacer(clock=clk, max_lag_s=2.0)
    p.delay(0.0)
    clk.t += 5.0
    assert p.delay(0.001) == 0.0
    assert p.slips == 1 and p.lag_s == 0.0
    assert p.wall_time_of(0.001) == pytest.approx(105.0)


def test_pacer_speedup_and_reset():
    clk = FakeClock()
    p = Pacer(speedup=2.0, clock=clk)
    p.delay(0.0)
    assert p.delay(1.0) == pytest.approx(0.5)
    p.reset()
    assert p.epoch_s is None and p.wall_time_of(3.0) == clk.t
    with pytest.raises(ValueError):
        Pacer(speedup=0.0)


def test_realtime_meter():
    clk = FakeClock()
    m = RealtimeMeter(clock=clk)
    m.sample(0.0)
    assert m.factor() is None
    t_sim = 0.0
    for k in range(1, 21):
        clk.t += 1.0
        t_sim += 1.0 if k <= 10 else 0.5  # real time, then half speed
        m.sample(t_sim)
    assert m.factor(5.0) == pytest.approx(0.5)
    assert m.factor() == pytest.approx(15.0 / 20.0)
