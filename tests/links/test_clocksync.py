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


def test_forged_timesync_replies_with_one_absurd_time_make_no_reboot():
    """Two forged copies (valid CRC, tc1 = int64 max) answering two of our requests a second apart
    (the flood's genuine replies lost in the kernel): their offsets agree within the tolerance, but
    the vehicle time did not advance between them: no reboot, the offset stays."""
    cs = ClockSync()
    exchange(cs, 60.0, 50.0, 0.001, 0.001)
    for t in (61.0, 62.0, 63.0):
        ts1 = cs.request(t)
        assert not cs.on_reply(2**63 - 1, ts1, t + 0.002)
    assert cs.reboots == 0 and cs.false_jumps == 3 and cs.offset == pytest.approx(50.0, abs=1e-6)
    exchange(cs, 64.0, 50.0, 0.001, 0.001)  # the genuine ones still count
    assert cs.reboots == 0 and cs.stale_replies == 0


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


def test_a_stalled_vehicle_clock_is_a_step_not_a_reboot():
    """The campaign's "reboot" under 20 % loss/duplication on a loaded machine: the simulator's
    clock stood still 1.8 s (its runner stalled, then its schedule slipped), so the TIMESYNC
    offset jumped by 1.8 s in two agreeing replies while the vehicle's time went on. A step:
    the TIMESYNC estimate restarts (on the new offset), nothing else; the streams keep their
    order. It was a reboot: every estimate and stream restarted mid-flight."""
    cs = ClockSync(reboot_backjump_s=1.0)
    for k in range(5):
        exchange(cs, 100.0 + k, 50.0, 0.002, 0.002)
    assert cs.stamp("ATTITUDE", 54.0, 104.01) is not None
    # two replies lost, and meanwhile the vehicle's clock stood still for 1.8 s: from now on it
    # is 1.8 s behind, its time still ahead of the last reply's
    for k in range(3):
        exchange(cs, 106.5 + k, 51.8, 0.002, 0.002)
    assert cs.reboots == 0 and cs.clock_steps == 1 and cs.false_jumps == 1
    assert cs.offset == pytest.approx(51.8, abs=1e-6)
    # the stream's order is kept: its next sample is stamped with the new offset
    t = cs.stamp("ATTITUDE", 56.9, 108.71)
    assert t == pytest.approx(108.7, abs=1e-3) and cs.out_of_order == 0


def test_a_clock_that_goes_back_is_still_a_reboot():
    cs = ClockSync(reboot_backjump_s=1.0)
    for k in range(5):
        exchange(cs, 100.0 + k, 50.0, 0.002, 0.002)
    exchange(cs, 110.0, 109.9, 0.002, 0.002)  # vehicle time 0.1 s: restarted
    exchange(cs, 111.0, 109.9, 0.002, 0.002)
    assert cs.reboots == 1 and cs.clock_steps == 0 and cs.offset == pytest.approx(109.9, abs=1e-6)


def test_every_frame_twice_changes_nothing():
    """Duplicated datagrams both ways: each TIMESYNC request answered twice (the second answer
    matches no request left), each reply and each sample delivered twice. No jump, no reboot,
    no sample out of order; the offset is the true one."""
    cs = ClockSync(reboot_backjump_s=1.0)
    t_v = 10.0
    for k in range(40):
        t_g = 100.0 + 0.25 * k
        ts1 = cs.request(t_g)
        tc1 = int(round((t_g + 0.001 - 90.0) * 1e9))
        for tc in (tc1, tc1, tc1 + 50_000, tc1 + 50_000):  # two answers, each twice
            cs.on_reply(tc, ts1, t_g + 0.002)
        for _ in range(5):
            t_v += 0.05
            assert cs.stamp("ATTITUDE", t_v, t_v + 90.003) is not None
            assert cs.stamp("ATTITUDE", t_v, t_v + 90.004) is not None  # its copy
    assert cs.reboots == 0 and cs.clock_steps == 0 and cs.false_jumps == 0
    assert cs.out_of_order == 0 and cs.stale_replies == 3 * 40
    assert cs.offset == pytest.approx(90.0, abs=1e-4)


def test_a_clock_step_is_followed_at_the_next_reply():
    """A simulator that fell behind real time steps its clock back by the slip (a quarter second
    or more): the first reply whose bound (offset ± rtt/2) misses the estimate's proves it, and the
    estimate follows at once instead of holding the old offset for a window of replies (issue 14
    §6); a reply within the bounds, however jittery, moves nothing."""
    cs = ClockSync(window=16)
    for k in range(16):
        exchange(cs, 100.0 + k, 50.0, 0.0005, 0.0005)  # best RTT 1 ms
    exchange(cs, 116.0, 50.0, 0.030, 0.0005)  # queued 30 ms: its bound still holds 50.0
    assert cs.clock_steps == 0 and cs.offset == pytest.approx(50.0, abs=1e-6)
    exchange(cs, 117.0, 50.3, 0.002, 0.002)  # the vehicle's clock fell 0.3 s behind ours
    assert cs.clock_steps == 1 and cs.reboots == 0
    assert cs.offset == pytest.approx(50.3, abs=1e-6)
    t_m = cs.stamp("ATTITUDE", 67.0, 117.31)  # measured at ground 117.30, received 10 ms later
    assert t_m == pytest.approx(117.30, abs=1e-6)
    exchange(cs, 118.0, 50.3, 0.0005, 0.0005)
    assert cs.clock_steps == 1 and cs.offset == pytest.approx(50.3, abs=1e-6)


def _drifting_link(rate_vehicle: float, seconds: float, *, jitter_s: float = 0.0, seed: int = 0,
                   period_s: float = 1.0, drift_period_s: float = 0.2):
    """A vehicle clock running at ``rate_vehicle`` times ours (t_v = 40 + rate (t_g - 100)), its
    TIMESYNC asked for as the link does (every ``period_s``, every ``drift_period_s`` while
    drifting), ATTITUDE at 15 Hz of its own time, 2 ms on the wire each way plus one-sided
    queueing up to ``jitter_s``. Returns the clock sync and, per sample, (true ground time of the
    measurement, stamped time)."""
    rng = np.random.default_rng(seed)
    cs = ClockSync(window=16)

    def tv(t_g: float) -> float:
        return 40.0 + rate_vehicle * (t_g - 100.0)

    out = []
    t_g, next_ts, next_att = 100.0, 100.0, 100.0
    while t_g < 100.0 + seconds:
        if t_g >= next_ts:
            q = float(rng.uniform(0.0, jitter_s))
            ts1 = cs.request(t_g)
            cs.on_reply(int(round(tv(t_g + 0.002 + q) * 1e9)), ts1, t_g + 0.004 + q)
            next_ts = t_g + (drift_period_s if cs.drifting else period_s)
        if t_g >= next_att:
            q = float(rng.uniform(0.0, jitter_s))
            t_m = cs.stamp("ATTITUDE", tv(t_g), t_g + 0.002 + q)
            assert t_m is not None
            out.append((t_g, t_m))
            next_att = t_g + 1.0 / (15.0 * rate_vehicle)
        t_g = round(t_g + 0.001, 6)
    return cs, out


def test_a_vehicle_clock_at_half_our_rate_is_tracked_between_replies():
    """ArduPilot SITL at half real time on a saturated machine: its clock falls 0.5 s behind ours
    every second. Held constant between 1 Hz replies, the offset made its attitude stamps up to
    0.5 s late, then stepped them (a 0.54 s gap in the attitude history, `no_attitude`, the
    flow-quality failsafe). Tracked, the drift is found within a few replies, the replies come
    every 0.2 s, and every stamp is within 20 ms of the truth."""
    cs, out = _drifting_link(0.5, 20.0)
    assert cs.drifting and cs.drift_rate == pytest.approx(0.5, abs=0.01)
    late = [(t, m) for t, m in out if t >= 105.0]
    assert max(abs(m - t) for t, m in late) < 0.02
    gaps = np.diff([m for _, m in late])
    assert gaps.max() < 1.0 / 7.5 + 0.03  # 15 Hz of vehicle time = 7.5 Hz of ours
    assert cs.reboots == 0 and cs.out_of_order == 0


def test_a_fast_vehicle_clock_is_tracked_too():
    """A simulator catching up (its clock faster than ours): the offset falls; tracked alike."""
    cs, out = _drifting_link(1.25, 12.0, jitter_s=0.005, seed=2)
    assert cs.drifting and cs.drift_rate == pytest.approx(-0.25, abs=0.01)
    assert max(abs(m - t) for t, m in out if t >= 106.0) < 0.02


def test_a_real_crystal_and_queueing_jitter_are_no_drift():
    """A clock off by 100 ppm, replies queued up to 20 ms: never drifting, one reply a second,
    the offset within a millisecond."""
    cs, out = _drifting_link(1.0 + 1e-4, 30.0, jitter_s=0.02, seed=5)
    assert not cs.drifting and cs.drift_rate == 0.0
    assert max(abs(m - t) for t, m in out if t >= 105.0) < 0.025


def test_one_clock_step_is_no_drift():
    """A stalled simulator steps its clock once (0.3 s): followed at the next reply, as before,
    and no drift is made of it (the replies on either side agree among themselves)."""
    cs = ClockSync(window=16)
    for k in range(8):
        exchange(cs, 100.0 + k, 50.0, 0.002, 0.002)
    for k in range(8):
        exchange(cs, 108.0 + k, 50.3, 0.002, 0.002)
        assert not cs.drifting
    assert cs.offset == pytest.approx(50.3, abs=1e-6) and cs.reboots == 0


def test_a_drift_that_ends_leaves_no_stale_offset():
    """SITL at half real time for 8 s, then on time again: during the drift and after it every
    stamp stays within 30 ms of the truth (the window's median must not bring back an offset from
    while it drifted), and the drift is over within the fit window."""
    cs = ClockSync(window=16)
    out = []

    def tv(t_g: float) -> float:  # half rate from 102 to 110, then 1:1 again
        return 40.0 + (t_g - 100.0) - 0.5 * min(max(t_g - 102.0, 0.0), 8.0)

    t_g, next_ts, next_att = 100.0, 100.0, 100.0
    while t_g < 125.0:
        if t_g >= next_ts:
            ts1 = cs.request(t_g)
            cs.on_reply(int(round(tv(t_g + 0.002) * 1e9)), ts1, t_g + 0.004)
            next_ts = t_g + (0.2 if cs.drifting else 1.0)
        if t_g >= next_att:
            t_m = cs.stamp("ATTITUDE", tv(t_g), t_g + 0.002)
            assert t_m is not None
            out.append((t_g, t_m))
            next_att = t_g + 1.0 / 15.0
        t_g = round(t_g + 0.001, 6)
    during = [abs(m - t) for t, m in out if 106.0 <= t < 110.0]
    after = [abs(m - t) for t, m in out if 111.0 <= t]
    assert max(during) < 0.03 and max(after) < 0.03, (max(during), max(after))
    assert not cs.drifting and cs.reboots == 0
