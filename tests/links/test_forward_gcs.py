"""A second ground station on the link (``--forward``, drivers/mavlink/forward.py), flying: the
built-in simulator in lockstep, the ground station, and a second GCS on a real UDP forward (a
pymavlink client; MAVProxy itself). Assertions on counts and wire order, not on wall-clock."""

from __future__ import annotations

import os
import re
import socket
import subprocess
import sys
import threading
import time

import pytest
from pymavlink import mavutil

from drivers.mavlink.codec import MavCodec, mav
from groundstation.cli.session import close_run, start_sim_flight
from groundstation.config import load_scenario
from groundstation.core.safety import FailsafeKind
from groundstation.flight.fsm import FlightState

pytestmark = pytest.mark.slow

OURS = (255, 190)
"""the ground station's system and component id (link.system_id, link.component_id)"""
BASE = ["flight.excite_before_engage=false", "flight.settle_s=0.5"]


def _free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = int(s.getsockname()[1])
    s.close()
    return port


class Wire:
    """The link's kept messages, decoded, in the order they were kept: (outgoing, t_s, msg)."""

    def __init__(self, link):
        self._link = link
        self._codec_out, self._codec_in = MavCodec(0, 0), MavCodec(0, 0)
        self.log: list[tuple[bool, float, object]] = []

    def drain(self) -> None:
        for raw in self._link.take_messages():
            codec = self._codec_out if raw.outgoing else self._codec_in
            self.log += [(raw.outgoing, raw.t_s, m) for m in codec.decode(raw.raw)]

    def sent(self, name: str, src: tuple[int, int] | None = None) -> list[int]:
        """Indices in :attr:`log` of the outgoing ``name`` messages (from ``src`` when given)."""
        return [i for i, (out, _, m) in enumerate(self.log) if out and m.get_type() == name and (
            src is None or (m.get_srcSystem(), m.get_srcComponent()) == src)]


def test_pymavlink_client_on_a_forward_reads_params_and_cannot_send_targets_while_we_command():
    port = _free_udp_port()
    client = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=200,
                                        source_component=190)
    cfg = load_scenario("flat", BASE + ["flight.follow_time_s=2",
                                        f'link.forward=["udpout:127.0.0.1:{port}"]'])
    run, sim = start_sim_flight(cfg, lockstep=True)
    link = run.app.link
    wire = Wire(link)
    seen: dict[str, list] = {}
    phase = {"asked": False, "targets": False}

    def target() -> None:
        client.mav.set_attitude_target_send(0, 1, 1, 0b111, [1.0, 0.0, 0.0, 0.0], 0, 0, 0, 0.5)

    def tick(app) -> None:
        wire.drain()
        while (m := client.recv_match(blocking=False)) is not None:
            seen.setdefault(m.get_type(), []).append(m)
        if not phase["asked"] and seen.get("HEARTBEAT"):
            phase["asked"] = True
            assert link.health().targets_sent == 0  # not commanding yet: a target passes
            client.mav.param_request_read_send(1, 1, b"MOT_THST_HOVER", -1)
            client.mav.param_request_list_send(1, 1)
            target()
            client.write(b"\xfd\x09garbage, not MAVLink\x00\xff" * 4)  # bad bytes: counted
        if not phase["targets"] and app.fsm.state in (FlightState.HOVER, FlightState.FOLLOWING) \
                and link.health().targets_sent > 5:
            phase["targets"] = True  # we command: the second GCS's set-points are refused
            for _ in range(3):
                target()
            client.mav.set_position_target_local_ned_send(0, 1, 1, 1, 0b110111111000, 0, 0, -2,
                                                          0, 0, 0, 0, 0, 0, 0, 0)
            client.mav.request_data_stream_send(1, 1, 0, 4, 1)  # its rates would replace ours

    run.on_tick = tick
    try:
        run.run_lockstep(8.0)  # a guided take-off (NAV_TAKEOFF), then our targets from ~6 s
        wire.drain()
        health = link.health()
        params = {str(m.param_id): m for m in seen.get("PARAM_VALUE", [])}
        n_params = len(sim.emulator.params)
        trans = [(round(tr.t_s - run.app.t_start_s, 2), tr.new.value) for tr in run.app.fsm.transitions]
    finally:
        close_run(run, sim)
        client.close()
    c = health.counters
    hb = [m for m in seen["HEARTBEAT"] if m.get_srcSystem() == 1]
    assert hb and hb[0].autopilot == mav.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert {"ATTITUDE", "HIGHRES_IMU", "COMMAND_ACK"} <= set(seen)  # every vehicle message
    assert params["MOT_THST_HOVER"].param_value == pytest.approx(0.39, abs=1e-6)
    indices = {m.param_index for m in seen["PARAM_VALUE"] if m.param_index < 65535}
    assert len(indices) == n_params == params["MOT_THST_HOVER"].param_count  # the whole list
    assert phase["targets"], ("the ground station never commanded", trans, health.targets_sent)
    assert c["forward_setpoints_refused"] == 4 and c["forward_rate_requests_refused"] == 1
    assert c["forward_bad_bytes"] > 0 and c["forward_passed"] >= 3
    theirs, ours = wire.sent("SET_ATTITUDE_TARGET", (200, 190)), wire.sent("SET_ATTITUDE_TARGET", OURS)
    assert len(theirs) == 1 and ours and theirs[0] < ours[0]  # only the one before we commanded
    assert not wire.sent("SET_POSITION_TARGET_LOCAL_NED") and not wire.sent("REQUEST_DATA_STREAM")
    assert c["forward_out"] >= len([1 for out, _, _ in wire.log if not out]) * 0.9


class _Enough(Exception):
    """ends a lockstep flight from its tick once the test has seen what it needs"""


class MavProxy:
    """MAVProxy (PyPI ``mavproxy``) headless, its console read line by line, commands on stdin."""

    def __init__(self, port: int, cwd: str):
        exe = os.path.join(os.path.dirname(sys.executable), "mavproxy.py")
        assert os.path.exists(exe), "MAVProxy missing: make installs it (pip install --no-deps mavproxy)"
        self.proc = subprocess.Popen(
            [sys.executable, exe, f"--master=udpin:127.0.0.1:{port}", "--no-state", "--nowait",
             "--default-modules=param,mode,cmdlong,misc"],  # no ftp: parameters by PARAM_REQUEST_LIST
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
            cwd=cwd, bufsize=1)
        self.lines: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line.rstrip())

    def said(self, text: str) -> bool:
        return any(text in line for line in list(self.lines))

    def send(self, command: str) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()

    def close(self) -> None:
        try:
            self.send("exit")
        except (BrokenPipeError, OSError):
            pass
        try:
            self.proc.wait(timeout=3.0)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(timeout=3.0)


def test_mavproxy_sees_vehicle_params_and_modes_and_its_mode_land_stops_our_commanding(tmp_path):
    port = _free_udp_port()
    proxy = MavProxy(port, str(tmp_path))
    cfg = load_scenario("flat", BASE + ["flight.follow_time_s=20",
                                        f'link.forward=["udpout:127.0.0.1:{port}"]'])
    run, sim = start_sim_flight(cfg, lockstep=True)
    link = run.app.link
    wire = Wire(link)
    state = {"land_sent": False}
    try:
        # on the ground, disarmed (no plan yet): the flight loop and the simulation run while
        # MAVProxy starts, connects and downloads the parameters
        app, last_seq, deadline = run.app, -1, time.monotonic() + 15.0
        while not proxy.said("Received ") and time.monotonic() < deadline:
            frame = app.video.wait(last_seq, 1.0 / cfg.flight.command_rate_min_hz)
            last_seq = frame.seq if frame is not None else last_seq
            app.tick(frame)
            wire.drain()
        proxy.send("param show MOT_THST_HOVER")

        def tick(app) -> None:
            wire.drain()
            if not state["land_sent"] and app.fsm.state is FlightState.FOLLOWING \
                    and proxy.said("Mode GUIDED_NOGPS"):  # it watched us commanding
                state["land_sent"] = True
                proxy.send("mode LAND")  # the operator on the second GCS takes over
            st = app.link.status
            if app.fsm.state is FlightState.ABORTED and st is not None and st.mode.value == "LAND":
                state.setdefault("aborted_s", app.clock.now())
                if app.clock.now() - state["aborted_s"] > 1.0:  # seen: no need to land it all
                    raise _Enough

        run.on_tick = tick
        with pytest.raises(_Enough):
            run.run_lockstep(20.0)
        wire.drain()
        sup, fsm, c = run.app.supervisor, run.app.fsm, link.health().counters
    finally:
        close_run(run, sim)
        proxy.close()
    n_params = len(sim.emulator.params)
    assert proxy.said("Detected vehicle 1:1") and proxy.said(f"Received {n_params} parameters")
    assert any(re.search(r"MOT_THST_HOVER\s+0\.3899", line) for line in proxy.lines), proxy.lines[-30:]
    assert proxy.said("Mode GUIDED_NOGPS")  # it watched our flight
    assert state["land_sent"]
    pilot = [f for f in sup.failsafes if f.kind is FailsafeKind.PILOT_OVERRIDE]
    assert pilot and "LAND" in pilot[0].reason, sup.failsafes
    assert [f.kind for f in sup.failsafes if not f.alarm][0] is FailsafeKind.PILOT_OVERRIDE
    after = [tr for tr in fsm.transitions if tr.t_s >= pilot[0].t_s]
    assert after[0].new is FlightState.ABORTED and "pilot took over (LAND)" in after[0].reason
    assert fsm.state is FlightState.ABORTED  # and stays there: the vehicle is the pilot's
    assert c["forward_mode_changes"] >= 1
    # in wire order: MAVProxy's mode change went to the vehicle, then none of our targets
    theirs = [i for i in wire.sent("COMMAND_LONG") + wire.sent("SET_MODE")
              if (wire.log[i][2].get_srcSystem(), wire.log[i][2].get_srcComponent()) != OURS
              and (wire.log[i][2].get_type() == "SET_MODE"
                   or int(wire.log[i][2].command) == mav.MAV_CMD_DO_SET_MODE)]
    ours = wire.sent("SET_ATTITUDE_TARGET", OURS)
    assert theirs and ours and max(ours) < min(theirs), (len(ours), theirs[:3])
    # ... and the vehicle reported LAND after it (none of ours after that either, a fortiori)
    land = [i for i, (out, _, m) in enumerate(wire.log) if not out and m.get_type() == "HEARTBEAT"
            and m.get_srcSystem() == 1 and m.custom_mode == mav.COPTER_MODE_LAND]
    assert land and land[0] > min(theirs)
    # and no mode change of ours fought it (no GUIDED_NOGPS re-asserted afterwards)
    ours_modes = [i for i in wire.sent("COMMAND_LONG", OURS)
                  if int(wire.log[i][2].command) == mav.MAV_CMD_DO_SET_MODE and i > min(theirs)]
    assert ours_modes == []
