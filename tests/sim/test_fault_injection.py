"""Faults injected while the simulator runs: in lockstep on the runner, in real time over the
simulator process's stdin (``FAULT`` → ``FAULTED``), and what the emulator then puts on the wire."""

from __future__ import annotations

import time

import pytest

from drivers.mavlink.codec import MavCodec
from drivers.sim.autopilot import make_emulator
from drivers.sim.childproc import ChildProcess
from drivers.sim.runner import SimRunner
from drivers.sim.world import World
from drivers.transport import pipe_pair
from groundstation.config import load_scenario


def _names(codec: MavCodec, data: bytes) -> list[str]:
    return [m.get_type() for m in codec.decode(data)]


def test_link_faults_on_the_emulators_wire():
    cfg = load_scenario("flat", ["sim.camera.rate_hz=5"])
    world = World(cfg)
    emu_end, gs_end = pipe_pair("t")
    emu = make_emulator(world, cfg, emu_end)
    runner = SimRunner(world, emu)
    codec = MavCodec(255, 190)
    gs_end.write(codec.encode("request_data_stream", 1, 1, 0, 20, 1))  # every stream at 20 Hz
    runner.advance_to(2.0)
    before = _names(codec, gs_end.read())
    assert "ATTITUDE" in before and "HEARTBEAT" in before
    assert runner.inject_fault("telemetry", 2.0) == pytest.approx(2.0, abs=0.01)
    runner.advance_to(3.9)
    during = _names(codec, gs_end.read())
    assert "HEARTBEAT" in during and "ATTITUDE" not in during and "RAW_IMU" not in during
    runner.advance_to(5.0)
    assert "ATTITUDE" in _names(codec, gs_end.read())  # back on schedule
    runner.inject_fault("position", 1.0)  # a GPS loss: the position messages stop, nothing else
    runner.advance_to(5.9)
    during = _names(codec, gs_end.read())
    assert "ATTITUDE" in during and "LOCAL_POSITION_NED" not in during
    assert "GLOBAL_POSITION_INT" not in during
    runner.advance_to(7.0)
    assert "LOCAL_POSITION_NED" in _names(codec, gs_end.read())
    runner.inject_fault("silent", 2.0)
    runner.advance_to(8.9)
    assert gs_end.read() == b""  # nothing at all, the heartbeat neither
    runner.advance_to(10.0)
    assert "HEARTBEAT" in _names(codec, gs_end.read())
    with pytest.raises(ValueError):
        runner.inject_fault("rain", 1.0)
    with pytest.raises(ValueError):
        runner.inject_fault("video", -1.0)
    assert runner.inject_fault("video", 1.0) == pytest.approx(10.0, abs=0.01)
    assert world.dropouts[-1].t_s == pytest.approx(10.0, abs=0.01)


@pytest.mark.slow
def test_fault_command_over_the_simulator_processs_stdin(tmp_path):
    child = ChildProcess("drivers.sim.serve", ["--scenario", "flat"], log_dir=tmp_path)
    child.start()
    try:
        # the world steps once its texture levels are built (seconds on busy cores): wait for it
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline and not any(  # a camera capture past 0: it steps
                tt.truth.t_s > 0.0 for tt in child.truth_history[-1:]):
            time.sleep(0.1)
        n = len(child.replies)
        child.send("FAULT", {"kind": "rain", "duration_s": 1.0})  # refused, logged; the sim goes on
        t_sent = time.monotonic()
        child.send("FAULT", {"kind": "telemetry", "duration_s": 1.0})
        rep = child.wait_reply("FAULTED", n, timeout_s=20.0)
        assert rep["kind"] == "telemetry" and rep["t_s"] > 0.0
        # the fault's start on the monotonic clock: after the command, before its answer
        assert t_sent - 0.05 <= rep["t_mono_s"] <= time.monotonic()
        assert child.running
        assert [k for k, _ in child.replies[n:]] == ["FAULTED"]
    finally:
        child.stop()
    assert "refused" in (tmp_path / "simulator.log").read_text()
