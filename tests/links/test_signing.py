"""MAVLink 2 signing (issue 12 item 1): the key file and ``groundstation keygen``, the codec's
checks (unsigned, wrong key, replay, a forged timestamp), and the ground station and the autopilot
emulator flying signed in lockstep, each refusing what is not signed with the key."""

from __future__ import annotations

import os
import stat

import pytest

from drivers.mavlink.codec import MavCodec, mav
from drivers.mavlink.signing import SigningError, load_key, wall_timestamp, write_key
from drivers.sim.autopilot import ArduPilotEmulator
from groundstation.cli.main import main
from groundstation.core.types import FlightMode
from groundstation.flight.preflight import link_identity_checks
from groundstation.ports import LinkLost, SigningState
from tests.links.lockrig import make_lockrig

KEY = bytes(range(1, 33))
OTHER = bytes(range(101, 133))


def _hb(codec: MavCodec, custom_mode: int = 0, base_mode: int = 0) -> bytes:
    return codec.encode("heartbeat", mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_ARDUPILOTMEGA,
                        base_mode, custom_mode, mav.MAV_STATE_STANDBY)


def _signed(key: bytes, sysid: int = 1, compid: int = 1, ts: int = 10**12) -> MavCodec:
    c = MavCodec(sysid, compid)
    c.enable_signing(key, ts)
    return c


# --- codec -------------------------------------------------------------------------------------

def test_codec_accepts_signed_refuses_unsigned_wrong_key_and_replay():
    rx = _signed(KEY, 255, 190, ts=10**12)
    tx = _signed(KEY, ts=10**12 + 5)
    frame = _hb(tx)
    assert len(rx.decode(frame)) == 1 and rx.signed_accepted == 1
    assert rx.decode(frame) == [] and rx.bad_signature == 1  # replayed: same timestamp
    assert rx.decode(_hb(MavCodec(1, 1))) == [] and rx.unsigned_refused == 1
    assert rx.decode(_hb(_signed(OTHER))) == [] and rx.bad_signature == 2
    assert rx.bad_frames == 0  # refusals are not counted as malformed bytes
    assert len(rx.decode(_hb(tx))) == 1  # the genuine stream goes on


def test_forged_frame_with_a_huge_timestamp_does_not_block_the_genuine_stream():
    """pymavlink records the stream timestamp before checking the signature; ours checks first."""
    rx = _signed(KEY, 255, 190)
    tx = _signed(KEY, ts=10**12 + 5)
    assert len(rx.decode(_hb(tx))) == 1
    forger = _signed(OTHER, ts=2**47)  # same stream (link 0, sysid 1, compid 1), wrong key
    assert rx.decode(_hb(forger)) == [] and rx.bad_signature == 1
    assert len(rx.decode(_hb(tx))) == 1


def test_two_ground_stations_with_the_same_ids_share_one_signing_stream():
    """As in ArduPilot's MAVLink C library (checked there): a stream is (link id, system,
    component); a second ground station with our ids and an older timestamp reads as a replay,
    one with its own system id is a new stream."""
    vehicle = _signed(KEY, 1, 1, ts=10**12)
    first = _signed(KEY, 255, 190, ts=10**12 + 6 * 10**6)  # took the vehicle's +60 s timestamp
    assert len(vehicle.decode(_hb(first))) == 1
    assert vehicle.decode(_hb(_signed(KEY, 255, 190, ts=10**12 + 100))) == []
    assert vehicle.bad_signature == 1
    assert len(vehicle.decode(_hb(_signed(KEY, 254, 190, ts=10**12 + 100)))) == 1


def test_outgoing_frames_are_signed_and_verified_by_a_peer_with_the_key():
    tx = _signed(KEY, 255, 190)
    frame = tx.encode("command_long", 1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
    assert frame[0] == mav.PROTOCOL_MARKER_V2 and frame[2] & mav.MAVLINK_IFLAG_SIGNED
    assert len(_signed(KEY, ts=1).decode(frame)) == 1
    assert MavCodec(1, 1).decode(frame)[0].get_type() == "COMMAND_LONG"  # signing is not secrecy


# --- key file and keygen -----------------------------------------------------------------------

def test_keygen_writes_a_private_32_byte_key_and_never_prints_it(tmp_path, capsys):
    path = tmp_path / "signing.key"
    assert main(["keygen", str(path)]) == 0
    key = path.read_bytes()
    assert len(key) == 32 and stat.S_IMODE(path.stat().st_mode) == 0o600
    out = capsys.readouterr()
    assert str(path) in out.out
    for text in (out.out, out.err):
        assert key.hex() not in text and key.hex().upper() not in text
    assert main(["keygen", str(path)]) == 2  # never overwritten by accident
    assert path.read_bytes() == key
    assert main(["keygen", "--force", str(path)]) == 0 and path.read_bytes() != key
    assert load_key(path) == path.read_bytes()


def test_bad_key_files_are_refused_naming_the_file_only(tmp_path):
    short = tmp_path / "short.key"
    short.write_bytes(b"x" * 31)
    os.chmod(short, 0o600)
    with pytest.raises(SigningError, match="31 bytes"):
        load_key(short)
    shared = tmp_path / "shared.key"
    write_key(shared)
    os.chmod(shared, 0o644)
    with pytest.raises(SigningError, match="readable by others") as exc:
        load_key(shared)
    assert shared.read_bytes().hex() not in str(exc.value)
    with pytest.raises(SigningError, match="missing.key"):
        load_key(tmp_path / "missing.key")


# --- lockstep: ground station and emulator both signing ---------------------------------------

@pytest.fixture
def key_file(tmp_path):
    path = tmp_path / "signing.key"
    write_key(path)
    return path


def _rig(key_file, *, setup: bool = False):
    data = {"link": {"signing_key_file": str(key_file), "signing_setup": setup}}
    return make_lockrig(data=data)


def test_signed_flight_in_lockstep(key_file):
    r = _rig(key_file)
    assert r.emu.ep.signing  # provisioned from the same key file
    r.link.connect(5.0)
    assert all(r.link.request_rates(r.cfg.link.rates_hz()).values())
    r.ready_to_fly()
    r.settle_at(1.5)
    assert abs(r.height() - 1.5) < 0.1
    h = r.link.health()
    assert h.signing is SigningState.ON
    assert h.counters["unsigned_refused"] == 0 and h.counters["bad_signature"] == 0
    assert h.counters["signed_accepted"] >= h.messages_received > 100  # every one signed
    e = r.emu.health()
    assert e["signed_accepted"] > 100 and e["unsigned_refused"] == 0 and e["bad_signature"] == 0
    checks = {c.name: c for c in link_identity_checks(h, r.cfg)}
    assert checks["signing"].ok and "signed accepted" in checks["signing"].detail


def test_emulator_refuses_wrongly_signed_and_unsigned_commands(key_file):
    r = _rig(key_file)
    r.link.connect(5.0)
    r.idle(r.cfg.sim.autopilot.estimator_ready_s + 0.5)  # arming would be accepted now
    assert r.link.commands.set_mode(FlightMode.GUIDED_NOGPS).accepted
    to_vehicle = r.link.session.transport
    e0 = r.emu.health()
    arm = ("command_long", 1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    to_vehicle.write(_signed(OTHER, 255, 190, ts=wall_timestamp() + 10**6).encode(*arm))
    to_vehicle.write(MavCodec(255, 190).encode(*arm))
    r.idle(0.5)
    e1 = r.emu.health()
    assert e1["bad_signature"] == e0["bad_signature"] + 1
    assert e1["unsigned_refused"] == e0["unsigned_refused"] + 1
    assert not r.emu.armed
    assert r.link.commands.arm().accepted and r.emu.armed  # our signed command goes through


def test_ground_station_refuses_an_unsigned_spoofed_heartbeat(key_file):
    r = _rig(key_file)
    r.link.connect(5.0)
    r.idle(1.0)
    before = r.link.health().counters["unsigned_refused"]
    armed = mav.MAV_MODE_FLAG_SAFETY_ARMED | mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    for _ in range(5):
        r.vehicle_end.write(_hb(MavCodec(1, 1), mav.COPTER_MODE_LAND, armed))
        r.vehicle_end.write(_hb(_signed(OTHER), mav.COPTER_MODE_LAND, armed))
        r.idle(0.1)
    r.idle(1.0)
    h = r.link.health()
    assert h.counters["unsigned_refused"] == before + 5 and h.counters["bad_signature"] >= 5
    st = r.link.status
    assert st is not None and st.custom_mode == 0 and not st.armed


def test_setup_signing_provisions_the_emulator_and_keeps_the_key_out_of_the_log(key_file):
    r = _rig(key_file, setup=True)
    assert not r.emu.ep.signing  # a vehicle without a key
    r.link.connect(5.0)
    assert r.emu.ep.signing
    r.idle(1.0)
    assert r.link.health().signing is SigningState.ON
    key = key_file.read_bytes()
    raw = b"".join(m.raw for m in r.link.take_messages())
    assert raw and key not in raw
    assert r.link.commands.set_mode(FlightMode.GUIDED_NOGPS).accepted  # signed commands work


def test_setup_signing_vehicle_signs_a_minute_ahead_and_our_stream_is_still_accepted(key_file):
    """As ArduPilot (GCS_Signing.cpp): after SETUP_SIGNING the vehicle signs from our
    initial_timestamp + 60 s; we take its timestamp up and our signed commands still pass."""
    r = _rig(key_file, setup=True)
    t_setup = wall_timestamp()
    r.link.connect(5.0)
    r.idle(0.5)
    assert r.link.session.codec.signing_timestamp >= t_setup + 60 * 100_000  # the vehicle's
    e0 = r.emu.health()
    assert r.link.commands.set_mode(FlightMode.GUIDED_NOGPS).accepted
    e1 = r.emu.health()
    assert e1["bad_signature"] == e0["bad_signature"] and e1["signed_accepted"] > e0["signed_accepted"]


def test_setup_signing_refused_while_armed_by_the_vehicle_and_by_the_driver(key_file):
    r = _rig(key_file)  # signed from boot with this key; a new key must not be taken armed
    r.link.connect(5.0)
    r.ready_to_fly()
    assert r.emu.armed
    s = r.link.session
    s.encode_send("setup_signing", 1, 1, list(OTHER), wall_timestamp())  # straight to it
    r.idle(0.5)
    assert "ERROR: Won't setup signing when armed" in [t.text for t in s.recent_texts]
    with pytest.raises(SigningError, match="armed"):
        r.link.setup_signing(OTHER)  # the driver says why, sends nothing
    assert r.link.session.codec.signing_key == key_file.read_bytes()
    assert r.link.commands.disarm(force=True).accepted  # still signed with the old key


def test_unprovisioned_vehicle_with_a_key_configured_fails_to_connect_with_the_reason(key_file):
    data = {"link": {"signing_key_file": str(key_file)}}
    r = make_lockrig(data=data, emulator_cls=ArduPilotEmulator)  # the vehicle has no key
    assert not r.emu.ep.signing
    with pytest.raises(LinkLost, match="signature"):
        r.link.connect(2.0)


def test_threaded_udp_link_signed_against_the_emulator(key_file):
    """Real time over loopback UDP, one reader thread: signed both ways; an unsigned ARM from a
    stranger's socket straight to the vehicle is refused by the vehicle."""
    import time

    from drivers.transport import UdpTransport
    from groundstation.core.types import AttitudeSample
    from tests.links.rig import make_rig

    r = make_rig("ardupilot", (f"link.signing_key_file={key_file}",))
    stranger = UdpTransport(remote=("127.0.0.1", r.transport.local_port))
    try:
        r.link.connect(10.0)
        assert all(r.link.request_rates({"ATTITUDE": 20.0}).values())
        assert r.wait(lambda: r.link.health().signing is SigningState.ON, 10.0)
        attitudes = 0
        end = time.monotonic() + 10.0
        while attitudes < 10 and time.monotonic() < end:
            attitudes += sum(isinstance(s, AttitudeSample) for s in r.link.poll())
            time.sleep(0.05)
        assert attitudes >= 10  # signed telemetry flows
        with r.runner.lock:
            before = r.emu.health()["unsigned_refused"]
        stranger.write(MavCodec(255, 190).encode("command_long", 1, 1,
                                                 mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 21196,
                                                 0, 0, 0, 0, 0))
        end = time.monotonic() + 5.0
        while time.monotonic() < end:
            with r.runner.lock:
                if r.emu.health()["unsigned_refused"] > before:
                    break
            time.sleep(0.05)
        with r.runner.lock:
            assert r.emu.health()["unsigned_refused"] == before + 1 and not r.emu.armed
        h = r.link.health()
        assert h.counters["unsigned_refused"] == 0 and h.counters["bad_signature"] == 0
    finally:
        stranger.close()
        r.link.close()
        r.runner.stop()
        r.transport.close()
