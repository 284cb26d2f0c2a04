"""SimRunner: lockstep stepping with the emulator and frame delivery; real-time pacing; the
clock."""

import threading
import time

import pytest

from drivers.sim.autopilot import make_emulator
from drivers.sim.runner import SimRunner
from drivers.sim.world import World
from drivers.transport import pipe_pair
from groundstation.config import load_config


@pytest.fixture(scope="module")
def cfg():
    return load_config()


def test_lockstep_advance_and_frames(cfg):
    w = World(cfg)
    _, ve = pipe_pair()
    emu = make_emulator(w, cfg, ve)
    frames = []
    r = SimRunner(w, emu, frames.append)
    r.advance_to(1.0)
    assert w.t_s == pytest.approx(1.0) and w.tick == 400 and r.ticks == 400
    r.advance_to(1.0)  # already there: nothing
    assert w.tick == 400
    r.advance_to(1.0001)
    assert w.tick == 401
    assert emu.time_boot_s == pytest.approx(w.t_s)
    # 25 Hz capture, 80 ms latency: frames up to t = 0.92 s delivered, in order
    assert 22 <= len(frames) <= 24
    assert [f.seq for f in frames] == sorted(f.seq for f in frames)
    assert all(f.t_deliver_s <= w.t_s for f in frames)


def test_runner_clock_sleep_advances_the_world(cfg):
    w = World(cfg)
    r = SimRunner(w, None)
    clk = r.clock()
    t0 = clk.now()
    clk.sleep(0.25)
    assert clk.now() - t0 == pytest.approx(0.25) and w.tick == 100


def test_realtime_pacing_and_stop(cfg):
    w = World(cfg)
    _, ve = pipe_pair()
    emu = make_emulator(w, cfg, ve)
    r = SimRunner(w, emu)
    t0 = time.monotonic()
    r.start_realtime()
    assert r.running
    time.sleep(1.5)
    with r.lock:  # consistent reads from another thread
        t_sim = w.t_s
        wall = time.monotonic() - t0
    r.stop()
    assert not r.running and r.error is None
    assert t_sim <= wall + 0.01  # never ahead of the wall clock
    assert t_sim > 0.5 * wall  # kept up (generously, on a loaded machine)
    assert emu.realtime_clock is None  # removed again on stop
    assert threading.active_count() >= 1
    n = w.tick
    time.sleep(0.1)
    assert w.tick == n  # stopped means stopped


def test_realtime_epoch_maps_world_time_to_the_monotonic_clock(cfg):
    w = World(cfg)
    r = SimRunner(w, None)
    r.start_realtime()
    try:
        time.sleep(0.5)
        with r.lock:
            predicted = r.realtime_epoch_s + w.t_s
            now = time.monotonic()
        assert 0.0 <= now - predicted < 0.2 + r.max_lag_s
    finally:
        r.stop()


def test_the_vehicle_clock_between_ticks_follows_the_world_through_a_stall(cfg):
    """The emulator answers TIMESYNC from ``realtime_now``. With the runner stalled (a loaded
    machine: here its lock held 0.8 s), that clock stays within ``max_lag_s`` of the world's
    instead of running on with the wall (ahead of the telemetry by the stall), and when the
    schedule then slips it does not go back (it went back by the stall, which the ground station
    took for a reboot)."""
    w = World(cfg)
    r = SimRunner(w, None)
    r.start_realtime()
    try:
        time.sleep(0.3)
        with r.lock:  # the runner cannot step: the wall runs ahead of the world
            time.sleep(0.8)
            during = r.realtime_now()
            t_w = w.t_s + r.slipped_s  # the world's time on the vehicle's clock
            assert t_w <= during <= t_w + r.max_lag_s + 1e-9, (during, w.t_s, r.slipped_s)
        seen = [during]
        end = time.monotonic() + 0.5
        while time.monotonic() < end:  # the runner catches up or slips: never back
            seen.append(r.realtime_now())
            time.sleep(0.002)
        assert all(b >= a for a, b in zip(seen, seen[1:], strict=False)), seen
        assert r.slips >= 1
    finally:
        r.stop()


def test_a_slip_stops_the_world_but_not_the_vehicle_clock(cfg):
    """When the machine cannot keep up, the runner gives up its schedule (a slip) and the world's
    time falls behind the wall clock for good; the vehicle's reported clock (message stamps,
    TIMESYNC answers) must not, or the ground receives its attitude stamped that far in the past
    (issue 14 §6). A stall held here with the runner's lock (the world cannot step)."""
    w = World(cfg)
    _, ve = pipe_pair()
    emu = make_emulator(w, cfg, ve)
    r = SimRunner(w, emu)
    r.start_realtime()
    try:
        time.sleep(0.3)
        with r.lock:
            before = emu.clock_s - time.monotonic()
            boot_before = emu.time_boot_s - time.monotonic()
            time.sleep(0.6)  # a stall: the world stands still, then the runner slips
        deadline = time.monotonic() + 10.0
        while r.slips == 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        time.sleep(0.2)
        with r.lock:
            after = emu.clock_s - time.monotonic()
            boot_after = emu.time_boot_s - time.monotonic()
    finally:
        r.stop()
    assert r.slips >= 1 and r.slipped_s >= r.max_lag_s
    assert boot_after < boot_before - 0.3  # the world fell behind by the stall
    assert abs(after - before) < r.max_lag_s  # the clock it reports did not (within one lag)
    assert emu.clock_s - emu.time_boot_s == pytest.approx(r.slipped_s)
