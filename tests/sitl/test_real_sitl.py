"""Against real ArduPilot SITL: ``ARDUPILOT_SITL=/path/to/arducopter pytest tests/sitl``.

Skipped (with the reason) when the variable is unset. Build the binary with ArduPilot's own
instructions (BUILD.md): ``./waf configure --board sitl && ./waf copter`` →
build/sitl/bin/arducopter.
Each test starts its own SITL instance on free ports and always stops it. Every flight is signed
(MAVLink 2, a key from ``groundstation keygen``, given to ArduPilot by SETUP_SIGNING).

ArduPilot's signing (libraries/GCS_MAVLink/GCS_Signing.cpp): SETUP_SIGNING stores the key and turns
signing on at once on every link; it then signs everything it sends, starting from the timestamp
we sent plus one minute; it refuses unsigned or wrongly signed messages except RADIO_STATUS and
RADIO, and except on channel 0 (SERIAL0, assumed to be USB: SITL's tcp 5760 + 10 N), which accepts
them. So the stranger below speaks on SERIAL1 (tcp 5762 + 10 N).
"""

from __future__ import annotations

import math
import os
import socket
import time
from dataclasses import replace
from pathlib import Path

import pytest

from drivers.clock import MonotonicClock
from drivers.mavlink.ardupilot import ArduPilotLink
from drivers.mavlink.signing import load_key, wall_timestamp
from drivers.sitl.process import port_free
from drivers.sitl.stack import SitlStack, SitlStackOptions
from groundstation.cli.main import main as cli_main
from groundstation.config import load_scenario
from groundstation.core.frames import GRAVITY_MPS2
from groundstation.ports import SigningState

BINARY = os.environ.get("ARDUPILOT_SITL", "")

pytestmark = [
    pytest.mark.sitl,
    pytest.mark.slow,
    pytest.mark.skipif(not BINARY, reason="ARDUPILOT_SITL is not set (path to an ArduPilot SITL "
                       "'arducopter' binary; build: ./waf configure --board sitl && ./waf copter)"),
    pytest.mark.skipif(bool(BINARY) and not os.access(BINARY, os.X_OK),
                       reason=f"ARDUPILOT_SITL={BINARY} is not an executable file"),
]


class Gcs:
    """A plain pymavlink ground station (no MAVProxy), per shared/MAVLINK.md."""

    def __init__(self, url: str, key: bytes | None = None, source_system: int = 255,
                 streams: bool = True) -> None:
        from pymavlink import mavutil

        self.m = mavutil.mavlink_connection(url, source_system=source_system,
                                            source_component=190)
        self.m.wait_heartbeat(timeout=30)
        self.last: dict[str, object] = {}
        self.texts: list[str] = []
        self.received = self.signed = self.refused = 0
        if key is not None:  # given in clear, unsigned (ArduPilot has no key yet), then signed
            self.m.mav.setup_signing_send(1, 1, list(key), wall_timestamp())
            self.m.setup_signing(key, sign_outgoing=True)  # no callback: unsigned is refused
        for msg_id, hz in ((30, 10.0), (32, 5.0)) if streams else ():  # ATTITUDE, LOCAL_POS
            self.m.mav.command_long_send(1, 1, 511, 0, msg_id, 1e6 / hz, 0, 0, 0, 0, 0)

    def pump(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        self.m.mav.heartbeat_send(6, 8, 0, 0, 0)
        while time.monotonic() < end:
            msg = self.m.recv_match(blocking=True, timeout=0.1)
            if msg is None:
                continue
            if msg.get_type() == "BAD_DATA":
                self.refused += msg.reason == "Invalid signature"
                continue
            self.received += 1  # signed on the wire (pymavlink without a key does not check)
            self.signed += bool(msg.get_header().incompat_flags & 1)  # MAVLINK_IFLAG_SIGNED
            self.last[msg.get_type()] = msg
            if msg.get_type() == "STATUSTEXT":
                self.texts.append(msg.text)

    def param(self, name: str) -> float:
        self.last.pop("PARAM_VALUE", None)
        for _ in range(5):
            self.m.mav.param_request_read_send(1, 1, name.encode(), -1)
            self.pump(0.5)
            pv = self.last.get("PARAM_VALUE")
            if pv is not None and pv.param_id == name:
                return float(pv.param_value)
        raise AssertionError(f"no PARAM_VALUE for {name}")

    def command(self, cmd: int, *params: float) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        self.m.mav.command_long_send(1, 1, cmd, 0, *p)

    @property
    def armed(self) -> bool:
        hb = self.last.get("HEARTBEAT")
        return bool(hb and hb.base_mode & 128)

    @property
    def mode(self) -> int | None:
        hb = self.last.get("HEARTBEAT")
        return None if hb is None else hb.custom_mode


def _keygen(tmp_path: Path) -> Path:
    path = tmp_path / "signing.key"
    assert cli_main(["keygen", str(path)]) == 0
    return path


def test_arm_take_off_hover_and_land_through_real_arducopter(tmp_path):
    cfg = load_scenario("flat")
    opts = SitlStackOptions(Path(BINARY), "flat", log_dir=tmp_path)
    with SitlStack(cfg, opts) as st:
        gcs = Gcs(st.mavlink_url, key=load_key(_keygen(tmp_path)))
        # our parameter file reached ArduPilot (trailing comments and all)
        assert gcs.param("FRAME_TYPE") == 1 and gcs.param("GUID_OPTIONS") == 8
        assert gcs.param("MOT_THST_HOVER") == pytest.approx(cfg.sim.autopilot.hover_throttle_param)
        t0 = time.monotonic()
        while not gcs.armed:
            assert time.monotonic() - t0 < 150, f"not armed; SITL said {gcs.texts[-5:]}"
            gcs.command(176, 1, 4)  # GUIDED
            gcs.pump(0.3)
            gcs.command(400, 1)  # arm
            gcs.pump(2.0)
        truth = st.truth()
        assert truth is not None and truth.landed  # at rest on the ground until now
        gcs.command(22, 0, 0, 0, 0, 0, 0, 1.0)  # NAV_TAKEOFF to 1 m
        heights = []
        for _ in range(16):
            gcs.pump(0.5)
            tr = st.truth()
            heights.append(tr.height_above_terrain_m - cfg.sim.vehicle.gear_height_m)
        hover = heights[-8:]  # the last 4 s
        assert min(hover) > 0.8 and max(hover) < 1.25, heights
        tr = st.truth()
        assert not tr.collided and not tr.on_ground
        assert tr.thrust_n == pytest.approx(st.bridge.ready["mass_kg"] * GRAVITY_MPS2, rel=0.05)
        tilt = math.degrees(2 * math.asin(min(1.0, math.hypot(tr.q_ned_frd[1], tr.q_ned_frd[2]))))
        assert tilt < 3.0
        gcs.command(176, 1, 9)  # LAND
        t1 = time.monotonic()
        while gcs.armed:
            assert time.monotonic() - t1 < 40, "did not land and disarm"
            gcs.pump(0.5)
        assert st.truth().landed and not st.truth().collided
        status = st.bridge.status
        assert status["bad_packets"] == 0 and status["restarts"] == 0
        # the whole flight signed: every message accepted was signed with our key
        assert gcs.received > 500 and gcs.signed == gcs.received, (gcs.signed, gcs.received)
        inst = st.instance
        gcs.m.close()
    assert port_free(5760 + 10 * inst) and port_free(9002 + 10 * inst, socket.SOCK_DGRAM)
    assert (tmp_path / "arducopter.log").read_text().count("JSON received") >= 1


def test_paper_experiment_converges_through_real_arducopter(tmp_path):
    """The whole scenario, flown by the ground station's flight application over SITL's MAVLink
    port: no collision, and the final height within 10 % of the expected d* (eq. 21)."""
    from groundstation.cli.sitl import SitlRun, sitl_overrides

    signing = [f"link.signing_key_file={_keygen(tmp_path)}", "link.signing_setup=true"]
    overrides = sitl_overrides(signing)
    cfg = load_scenario("paper-experiment", overrides)
    opts = SitlStackOptions(Path(BINARY), "paper-experiment", tuple(overrides))
    with SitlRun(cfg, opts, None) as run:
        rep = run.fly()
        assert run.run is not None
        health = run.run.app.link.health()
    assert health.signing is SigningState.ON
    assert health.counters["signed_accepted"] > 1000 and health.counters["bad_signature"] == 0
    assert rep["collided"] is False, rep.get("collision")
    assert rep["exit_reason"] == "completed", (rep["exit_reason"], rep["plan_detail"],
                                               rep["failsafes"], rep["sitl"].get("warning"))
    assert rep["d_star_m"] is not None and abs(rep["d_final_rel_error"]) < 0.10, rep


def test_signing_set_up_on_real_arducopter_refuses_an_unsigned_stranger(tmp_path):
    """Our driver gives ArduPilot the key (SETUP_SIGNING), ArduPilot then signs on every link;
    an unsigned PARAM_SET on SERIAL1 is ignored, the same one signed by a second ground station
    (its own system id, as MAVLink wants) with the key and no set-up on SERIAL2 is applied."""
    key_file = _keygen(tmp_path)
    cfg = load_scenario("flat", [f"link.signing_key_file={key_file}", "link.signing_setup=true"])
    opts = SitlStackOptions(Path(BINARY), "flat", video=False, log_dir=tmp_path)
    with SitlStack(cfg, opts) as st:
        base = 5760 + 10 * (st.instance or 0)
        link = ArduPilotLink(st.mavlink_url, MonotonicClock(), cfg.link)
        friend = ArduPilotLink(f"tcp:127.0.0.1:{base + 3}", MonotonicClock(),
                               replace(cfg.link, signing_setup=False, system_id=254))
        stranger = None
        try:
            link.connect()  # SETUP_SIGNING, then waits for a correctly signed message
            link.request_rates({"ATTITUDE": 10.0})
            c0 = dict(link.health().counters)
            time.sleep(3.0)
            h = link.health()
            assert h.signing is SigningState.ON
            got = h.counters["signed_accepted"] - c0["signed_accepted"]
            assert got >= 20  # ATTITUDE at 10 Hz and the heartbeat, all signed
            assert h.counters["unsigned_refused"] == c0["unsigned_refused"]
            assert h.counters["bad_signature"] == c0["bad_signature"] == 0
            before = link.params.get("GUID_TIMEOUT")  # 1 s in our parameter file
            value = 2.5 if abs(before - 2.5) > 0.1 else 1.5

            stranger = Gcs(f"tcp:127.0.0.1:{base + 2}", source_system=253, streams=False)
            for _ in range(3):
                stranger.m.mav.param_set_send(1, 1, b"GUID_TIMEOUT", value, 9)  # REAL32
                stranger.pump(0.5)
            assert stranger.received >= 1 and stranger.signed == stranger.received  # SERIAL1 too
            assert link.params.get("GUID_TIMEOUT") == pytest.approx(before)  # ignored

            friend.connect()
            assert friend.params.set("GUID_TIMEOUT", value) == pytest.approx(value)
            assert link.params.get("GUID_TIMEOUT") == pytest.approx(value)
            assert friend.health().signing is SigningState.ON
        finally:
            if stranger is not None:
                stranger.m.close()
            friend.close()
            link.close()
