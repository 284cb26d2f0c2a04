"""The ArduPilot-like emulator's MAVLink protocol, driven by a bare pymavlink ground station in
lockstep (shared/MAVLINK.md is the reference: what real ArduCopter 4.7 SITL does)."""

import numpy as np
import pytest

from drivers.mavlink.codec import MavCodec, mav
from tests.sim.mavclient import GcsClient

ACCEPTED, DENIED, UNSUPPORTED, FAILED = (mav.MAV_RESULT_ACCEPTED, mav.MAV_RESULT_DENIED,
                                         mav.MAV_RESULT_UNSUPPORTED, mav.MAV_RESULT_FAILED)
ATTITUDE = mav.MAVLINK_MSG_ID_ATTITUDE


@pytest.fixture
def c():
    return GcsClient()


def test_heartbeat_identity_and_no_telemetry_until_requested(c):
    msgs = c.run(3.0)
    kinds = {m.get_type() for m in msgs}
    assert kinds <= {"HEARTBEAT", "STATUSTEXT"}, kinds
    hbs = [m for m in msgs if m.get_type() == "HEARTBEAT"]
    assert 3 <= len(hbs) <= 4  # 1 Hz
    hb = hbs[-1]
    assert (hb.type, hb.autopilot, hb.custom_mode, hb.base_mode) == (2, 3, 0, 89)
    assert hbs[0].system_status == mav.MAV_STATE_BOOT and hb.system_status == mav.MAV_STATE_STANDBY
    assert hbs[0].get_srcSystem() == 1 and hbs[0].get_srcComponent() == 1
    assert hbs[0].get_msgbuf()[0] == 0xFD  # MAVLink 2


def test_message_interval_whole_milliseconds(c):
    assert c.ack(mav.MAV_CMD_SET_MESSAGE_INTERVAL, ATTITUDE, 66666) == ACCEPTED
    c.command(mav.MAV_CMD_GET_MESSAGE_INTERVAL, ATTITUDE)
    got = c.run_until(lambda m: m.get_type() == "MESSAGE_INTERVAL", 1.0)
    assert [m.interval_us for m in got if m.get_type() == "MESSAGE_INTERVAL"] == [66000]
    msgs = c.run(10.0)
    att = [m for m in msgs if m.get_type() == "ATTITUDE"]
    rate = (len(att) - 1) / ((att[-1].time_boot_ms - att[0].time_boot_ms) * 1e-3)
    assert rate == pytest.approx(1000.0 / 66.0, rel=0.01)  # 15.15 Hz, as measured on SITL
    assert c.ack(mav.MAV_CMD_SET_MESSAGE_INTERVAL, ATTITUDE, -1) == ACCEPTED
    c.run(0.2)
    assert not [m for m in c.run(2.0) if m.get_type() == "ATTITUDE"]


def test_message_interval_refusals_as_ardupilot(c):
    t0 = c.t
    assert c.ack(mav.MAV_CMD_SET_MESSAGE_INTERVAL, ATTITUDE, 2000) == DENIED
    assert c.ack(mav.MAV_CMD_SET_MESSAGE_INTERVAL, ATTITUDE, 4000) == ACCEPTED
    assert c.ack(mav.MAV_CMD_SET_MESSAGE_INTERVAL, ATTITUDE, 100000, 1) == DENIED  # param3 != 0
    assert c.ack(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 999, 100000) == DENIED
    assert c.ack(mav.MAV_CMD_SET_MESSAGE_INTERVAL, float("nan"), 100000) == DENIED
    texts = c.texts(t0)
    assert "Requested rate for message ID 30 too fast. Increase SCHED_LOOP_RATE" in texts
    assert "No ap_message for mavlink id (999)" in texts


def test_every_stream_the_ground_station_uses(c):
    c.run(2.1)  # estimator ready: GPS-like position available
    ids = {"ATTITUDE": 30, "HIGHRES_IMU": 105, "SCALED_IMU": 26, "RAW_IMU": 27,
           "LOCAL_POSITION_NED": 32, "GLOBAL_POSITION_INT": 33, "VFR_HUD": 74, "SYS_STATUS": 1,
           "BATTERY_STATUS": 147}
    for mid in ids.values():
        assert c.ack(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mid, 100000) == ACCEPTED
    msgs = c.run(2.0)
    by = {}
    for m in msgs:
        by.setdefault(m.get_type(), []).append(m)
    for name in ids:
        assert 17 <= len(by.get(name, [])) <= 21, name
    imu = by["HIGHRES_IMU"][-1]
    assert imu.zacc == pytest.approx(-9.81, abs=0.3) and abs(imu.xgyro) < 0.05
    s = by["SCALED_IMU"][-1]
    assert s.zacc == pytest.approx(-1000, abs=40)  # milli-g, as ArduPilot
    g = by["GLOBAL_POSITION_INT"][-1]
    assert g.lat == pytest.approx(-35.363261e7, abs=100) and g.alt == pytest.approx(584000, abs=500)
    assert by["SYS_STATUS"][-1].voltage_battery > 10000
    assert by["BATTERY_STATUS"][-1].voltages[0] > 10000


def test_request_data_stream_and_request_message(c):
    c.send("request_data_stream", 1, 1, mav.MAV_DATA_STREAM_EXTRA1, 10, 1)
    assert 18 <= sum(m.get_type() == "ATTITUDE" for m in c.run(2.0)) <= 21
    assert c.ack(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == ACCEPTED
    v = c.last("AUTOPILOT_VERSION")
    assert v is not None and v.flight_sw_version >> 24 == 4
    assert v.capabilities & mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert c.ack(mav.MAV_CMD_REQUEST_MESSAGE, 999) == FAILED


def test_timesync_reply_carries_vehicle_time(c):
    c.run(1.5)
    c.send("timesync", 0, 123456789)
    got = [m for m in c.run_until(lambda m: m.get_type() == "TIMESYNC", 0.5)
           if m.get_type() == "TIMESYNC"]
    assert got and got[0].ts1 == 123456789
    assert got[0].tc1 * 1e-9 == pytest.approx(c.vehicle_t, abs=0.02)


def test_parameters_as_ardupilot(c):
    p = c.param("GUID_OPTIONS")
    assert p is not None and p.param_value == 0.0 and p.param_type == mav.MAV_PARAM_TYPE_INT32
    n = p.param_count
    r = c.set_param("GUID_OPTIONS", 8.0, mav.MAV_PARAM_TYPE_INT32)
    assert r.param_value == 8.0 and r.param_index == 65535
    assert c.set_param("GUID_TIMEOUT", 1.5).param_value == pytest.approx(1.5)
    # integers: rounded and clamped to the type range (AP_Param::set_float)
    assert c.set_param("DISARM_DELAY", 300.0, mav.MAV_PARAM_TYPE_INT8).param_value == 127.0
    assert c.set_param("DISARM_DELAY", 4.999, mav.MAV_PARAM_TYPE_INT8).param_value == 5.0
    # read-only: denied with a STATUSTEXT and the old value
    t0 = c.t
    assert c.set_param("FORMAT_VERSION", 1.0).param_value == 120.0
    assert "Param write denied (FORMAT_VERSION)" in c.texts(t0)
    # unknown names and non-finite values get no answer at all
    assert c.set_param("NO_SUCH_PARAM", 1.0, timeout=0.5) is None
    assert c.set_param("GUID_TIMEOUT", float("nan"), timeout=0.5) is None
    assert c.param("GUID_TIMEOUT").param_value == pytest.approx(1.5)
    assert c.param("NO_SUCH_PARAM", timeout=0.5) is None
    c.send("param_request_list", 1, 1)
    names = {m.param_id for m in c.run(1.0) if m.get_type() == "PARAM_VALUE"}
    assert len(names) == n and {"MOT_THST_HOVER", "FS_GCS_ENABLE", "ANGLE_MAX"} <= names


def test_modes(c):
    c.run(1.1)
    assert c.ack(mav.MAV_CMD_DO_SET_MODE, 1, 20) == ACCEPTED
    c.run(1.05)
    assert c.last("HEARTBEAT").custom_mode == 20
    c.send("set_mode", 1, 1, 2)
    c.run(1.05)
    assert c.last("HEARTBEAT").custom_mode == 2
    assert c.ack(mav.MAV_CMD_DO_SET_MODE, 1, 77) == FAILED
    assert c.ack(mav.MAV_CMD_DO_SET_MODE, 0, 4) == DENIED  # custom-mode flag missing
    assert c.ack(mav.MAV_CMD_DO_SET_MODE, float("nan"), 4) == DENIED


def test_guided_needs_position_when_armed():
    c = GcsClient(["sim.autopilot.gps=false"])
    c.run(2.1)
    assert c.ack(mav.MAV_CMD_DO_SET_MODE, 1, 20) == ACCEPTED
    assert c.ack(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ACCEPTED
    t0 = c.t
    assert c.ack(mav.MAV_CMD_DO_SET_MODE, 1, 4) == FAILED
    assert "Mode change to GUIDED failed: requires position" in c.texts(t0)
    # without a position source LOCAL_POSITION_NED never comes, GLOBAL_POSITION_INT is zeros
    c.ack(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 32, 100000)
    c.ack(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 33, 100000)
    msgs = c.run(1.0)
    assert not [m for m in msgs if m.get_type() == "LOCAL_POSITION_NED"]
    g = [m for m in msgs if m.get_type() == "GLOBAL_POSITION_INT"]
    assert g and all(m.lat == 0 and m.lon == 0 and m.vx == 0 for m in g)


def test_bad_input_is_dropped_and_counted(c):
    rng = np.random.default_rng(7)
    good = MavCodec(255, 190)
    c.run(0.5)
    for _ in range(50):
        c.gs.write(rng.integers(0, 256, int(rng.integers(1, 80)), dtype=np.uint8).tobytes())
        frame = good.encode("heartbeat", 6, 8, 0, 0, 4)
        c.gs.write(frame[: int(rng.integers(1, len(frame)))])  # truncated
        c.gs.write(b"\xfd\x09\x00\x00\x00\xff\xbe\x00\x00\x00" + bytes(11))  # bad CRC
        c.run(0.01)
    c.run(0.1)
    # still answering
    assert c.ack(mav.MAV_CMD_SET_MESSAGE_INTERVAL, ATTITUDE, 100000) == ACCEPTED
    h = c.emu.health()
    assert h["bad_bytes"] > 1000 and h["bad_frames"] >= 50
    assert c.ack(31999, 1) == UNSUPPORTED
    assert c.emu.health()["unsupported_commands"] == 1
    # addressed to another system: ignored
    c.command(mav.MAV_CMD_DO_SET_MODE, 1, 2, target=9)
    assert not [m for m in c.run(0.5) if m.get_type() == "COMMAND_ACK"]
    assert c.emu.health()["not_for_us"] >= 1
    # absurd fields do not stop it
    c.target((float("nan"), 0, 0, 0), float("inf"))
    c.send("param_set", 1, 1, b"GUID_TIMEOUT", float("inf"), 9)
    assert c.ack(mav.MAV_CMD_COMPONENT_ARM_DISARM, float("nan")) == UNSUPPORTED
    assert c.run(1.1)


def test_reboot_restarts_time_and_forgets_rates(c):
    c.run(3.0)
    assert c.ack(mav.MAV_CMD_SET_MESSAGE_INTERVAL, ATTITUDE, 100000) == ACCEPTED
    before = [m.time_boot_ms for m in c.run(1.0) if m.get_type() == "ATTITUDE"]
    assert min(before) > 3000
    assert c.ack(mav.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1) == ACCEPTED
    msgs = c.run(1.5)
    assert not [m for m in msgs if m.get_type() == "ATTITUDE"]  # rates lived in RAM
    assert c.ack(mav.MAV_CMD_SET_MESSAGE_INTERVAL, ATTITUDE, 100000) == ACCEPTED
    after = [m.time_boot_ms for m in c.run(1.0) if m.get_type() == "ATTITUDE"]
    assert after and max(after) < 3000 < min(before)
    assert c.emu.reboots == 1


def _ftp(c: GcsClient, seq: int, op: int, *, size: int = 0, offset: int = 0, data: bytes = b"",
         session: int = 3) -> list[tuple]:
    """One MAVFTP request; the replies as (seq, session, opcode, size, req_opcode, burst_complete,
    offset, data)."""
    import struct

    req = struct.pack("<HBBBBBBI", seq, session, op, size or len(data), 0, 0, 0, offset) + data
    c.send("file_transfer_protocol", 0, 1, 1, list(req.ljust(251, b"\0")))
    out = []
    for m in c.run(0.1):
        if m.get_type() == "FILE_TRANSFER_PROTOCOL":
            assert (m.target_system, m.target_component) == (255, 190)
            raw = bytes(m.payload)
            s_, se, o, n, ro, bc, _, off = struct.unpack_from("<HBBBBBBI", raw)
            out.append((s_, se, o, n, ro, bc, off, raw[12:12 + n]))
    return out


def _decode_pck(data: bytes) -> dict[str, float]:
    """ArduPilot's param.pck (AP_Filesystem_Param.cpp's format), decoded independently."""
    import struct

    magic, count, total = struct.unpack_from("<HHH", data)
    assert magic == 0x671B and count == total
    out, last, i = {}, b"", 6
    while i < len(data):
        if data[i] == 0:  # pad
            i += 1
            continue
        ptype, lens = data[i], data[i + 1]
        common, n = lens & 0xF, (lens >> 4) + 1
        name = last[:common] + data[i + 2:i + 2 + n]
        fmt = {1: "<b", 2: "<h", 3: "<i", 4: "<f"}[ptype & 0xF]
        out[name.decode()] = struct.unpack_from(fmt, data, i + 2 + n)[0]
        i += 2 + n + struct.calcsize(fmt)
        last = name
    assert len(out) == total
    return out


def test_mavftp_serves_the_parameters_as_param_pck_like_ardupilot():
    # MAVProxy asks for @PARAM/param.pck over MAVFTP before PARAM_REQUEST_LIST (GCS_FTP.cpp's
    # replies: the size on open, burst chunks to the end, burst_complete, then EndOfFile)
    import struct

    c = GcsClient()
    c.run(0.2)
    c.set_param("GUID_TIMEOUT", 1.5)
    name = b"@PARAM/param.pck?withdefaults=1"
    (opened,) = _ftp(c, 7, 4, data=name)  # OpenFileRO
    assert opened[:5] == (8, 3, 128, 4, 4)
    size = struct.unpack("<I", opened[7])[0]
    replies = _ftp(c, 8, 15, size=80)  # BurstReadFile, 80-byte chunks
    acks, eof = replies[:-1], replies[-1]
    assert [r[0] for r in replies] == list(range(9, 9 + len(replies)))  # seq + 1, + 2, ...
    assert [r[6] for r in acks] == list(range(0, size, 80)) and acks[-1][5] == 1
    assert eof[2:5] == (129, 1, 15) and eof[6] == size and eof[7] == bytes([6])  # EndOfFile
    data = b"".join(r[7] for r in acks)
    assert len(data) == size
    params = _decode_pck(data)
    assert set(params) == {p.name for p in c.emu.params.all()}
    assert params["GUID_TIMEOUT"] == 1.5 and params["FRAME_CLASS"] == 1  # the values now
    assert params["MOT_THST_HOVER"] == pytest.approx(0.39, abs=1e-6)
    (one,) = _ftp(c, 20, 5, size=10, offset=6)  # ReadFile: one chunk at an offset
    assert one[2] == 128 and one[6] == 6 and one[7] == data[6:16]
    assert _ftp(c, 21, 5, size=10, offset=size)[0][7] == bytes([6])  # past the end: EndOfFile
    assert _ftp(c, 22, 1)[0][2:5] == (128, 0, 1)  # TerminateSession: acknowledged, file closed
    assert _ftp(c, 23, 15)[0][2:] == (129, 1, 15, 0, 0, bytes([10]))  # nothing open: FileNotFound
    assert _ftp(c, 24, 4, data=b"/APM/LOGS/1.BIN")[0][7] == bytes([10])  # no such file
    assert _ftp(c, 25, 99)[0][7] == bytes([1])  # an unknown opcode: Fail
    assert _ftp(c, 26, 128) == []  # a stray reply: no answer
    try:  # the decoder MAVProxy itself uses, when it is installed
        from MAVProxy.modules.lib.param_ftp import ftp_param_decode
    except ImportError:
        return
    pd = ftp_param_decode(data)
    assert {n.decode(): v for n, v, _ in pd.params} == params


def test_mavftp_on_px4_finds_no_file():
    c = GcsClient(["sim.autopilot.personality=px4"])
    c.run(0.2)
    (r,) = _ftp(c, 1, 4, data=b"@PARAM/param.pck")
    assert r[2] == 129 and r[7] == bytes([10])
