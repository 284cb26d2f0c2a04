"""Clock sync (TIMESYNC offset, RTT, jitter filtering, reboots) and the rate meter: pure logic."""

import numpy as np
import pytest

from drivers.clocksync import ClockSync
from drivers.rates import RateMeter


def exchange(cs: ClockSync, t_ground: float, offset: float, up: float, down: float) -> None:
    ts1 = cs.request(t_ground)
    tc1 = int(round((t_ground + up - offset) * 1e9))
    cs.on_reply(tc1, ts1, t_ground + up + down)


def test_offset_and_rtt_with_queueing_jitter():
    rng = np.random.default_rng(3)
    cs = ClockSync(window=16)
    true = 1234.5678
    for k in range(40):
        # symmetric 0.3 ms wire delay plus one-sided queueing delays up to 20 ms
        q = float(rng.exponential(0.005))
        exchange(cs, 2000.0 + k, true, 0.0003 + q, 0.0003)
    assert cs.synced
    assert cs.offset == pytest.approx(true, abs=0.002)
    assert cs.rtt_s == pytest.approx(0.0006, abs=0.002)


def test_stamping_before_sync_uses_the_lower_envelope():
    cs = ClockSync()
    for k in range(20):
        t_v = 5.0 + 0.05 * k
        lat = 0.010 + (0.02 if k % 3 else 0.0)
        t_m = cs.stamp("ATTITUDE", t_v, 1000.0 + t_v + lat)
        assert t_m <= 1000.0 + t_v + lat
    assert cs.offset_s() == pytest.approx(1000.010, abs=1e-9)
    assert not cs.synced


def test_out_of_order_dropped_and_reboot_detected():
    cs = ClockSync(reboot_backjump_s=1.0)
    exchange(cs, 149.0, 50.0, 0.001, 0.001)
    assert cs.stamp("IMU", 100.0, 150.01) is not None
    assert cs.stamp("IMU", 99.95, 150.02) is None  # 50 ms back: out of order
    assert cs.out_of_order == 1
    assert cs.stamp("ATTITUDE", 99.95, 150.02) is not None  # per stream
    assert cs.stamp("IMU", 0.5, 151.0) is None  # 99.5 s back: a reboot if the next sample agrees
    assert cs.reboots == 0 and cs.false_jumps == 1
    t = cs.stamp("ATTITUDE", 0.52, 151.02)  # it does: the new clock advanced with the ground's
    assert cs.reboots == 1 and not cs.synced and t == pytest.approx(151.02)
    exchange(cs, 152.0, 150.5, 0.001, 0.001)
    assert cs.offset == pytest.approx(150.5, abs=1e-6)


def test_timesync_detects_a_clock_jump_and_ignores_foreign_replies():
    cs = ClockSync()
    exchange(cs, 60.0, 50.0, 0.001, 0.001)
    assert not cs.on_reply(123, 999, 61.0)  # not our ts1
    assert cs.stale_replies == 1
    exchange(cs, 61.0, 50.0, 0.001, 0.001)
    ts1 = cs.request(62.0)
    assert not cs.on_reply(2**63 - 1, ts1, 62.002)  # a bad frame answering our request: no reboot
    assert cs.reboots == 0 and cs.false_jumps == 1 and cs.offset == pytest.approx(50.0, abs=1e-6)
    exchange(cs, 90.0, 80.0, 0.001, 0.001)  # vehicle time jumped back by 30 s ...
    assert cs.reboots == 0 and cs.offset == pytest.approx(50.0, abs=1e-6)
    exchange(cs, 91.0, 80.0, 0.001, 0.001)  # ... and the next reply agrees: a reboot
    assert cs.reboots == 1 and cs.offset == pytest.approx(80.0, abs=1e-6)


def test_rate_meter():
    m = RateMeter(window_s=3.0)
    for k in range(100):
        m.tick("A", 0.066 * k)
    assert m.rate("A", 0.066 * 99) == pytest.approx(1 / 0.066, rel=1e-6)
    assert m.rate("A", 0.066 * 99 + 1.0) < 12.0  # stopped: decays
    assert m.rate("A", 0.066 * 99 + 3.5) == 0.0
    assert m.rate("nothing", 1.0) == 0.0
    assert m.counts["A"] == 100


def test_a_lone_far_jump_is_no_reboot():
    """One corrupted or forged frame with a valid checksum, far back or far ahead, between
    genuine ones: dropped and counted, the clock sync keeps its offset."""
    cs = ClockSync(reboot_backjump_s=1.0)
    exchange(cs, 149.0, 50.0, 0.001, 0.001)
    t_v = 99.0
    for k in range(50):
        t_v += 0.02
        t_r = t_v + 50.001
        assert cs.stamp("ATTITUDE", t_v, t_r) is not None
        if k % 5 == 0:
            assert cs.stamp("ATTITUDE", 0.0, t_r) is None  # time_boot_ms = 0
            assert cs.stamp("ATTITUDE", 0.0, t_r) is None  # twice: not a clock that advances
        if k % 7 == 0:
            assert cs.stamp("IMU", t_v + 3600.0, t_r) is None  # an hour in the future
    assert cs.reboots == 0 and cs.synced and cs.offset == pytest.approx(50.0, abs=1e-3)
    assert cs.false_jumps == 10 * 2 + 8


def test_a_clock_step_is_followed_at_the_next_reply():
    """A simulator that fell behind real time steps its clock back by the slip (a quarter second
    or more): the first reply whose bound (offset ± rtt/2) misses the estimate's proves it, and the
    estimate follows at once instead of holding the old offset for a window of replies (issue 14
    §6); a reply within the bounds, however jittery, moves nothing."""
    cs = ClockSync(window=16)
    for k in range(16):
        exchange(cs, 100.0 + k, 50.0, 0.0005, 0.0005)  # best RTT 1 ms
    exchange(cs, 116.0, 50.0, 0.030, 0.0005)  # queued 30 ms: its bound still holds 50.0
    assert cs.steps == 0 and cs.offset == pytest.approx(50.0, abs=1e-6)
    exchange(cs, 117.0, 50.3, 0.002, 0.002)  # the vehicle's clock fell 0.3 s behind ours
    assert cs.steps == 1 and cs.reboots == 0
    assert cs.offset == pytest.approx(50.3, abs=1e-6)
    t_m = cs.stamp("ATTITUDE", 67.0, 117.31)  # measured at ground 117.30, received 10 ms later
    assert t_m == pytest.approx(117.30, abs=1e-6)
    exchange(cs, 118.0, 50.3, 0.0005, 0.0005)
    assert cs.steps == 1 and cs.offset == pytest.approx(50.3, abs=1e-6)
