"""The JSON backend's wire format, byte for byte (SIM_JSON.cpp / .h at ArduPilot 90700977)."""

from __future__ import annotations

import json
import math
import struct
from dataclasses import replace

import pytest

from drivers.sitl.protocol import (
    KEYTABLE,
    MAGIC_16,
    MAGIC_32,
    SIZE_16,
    SIZE_32,
    PhysicsState,
    ProtocolError,
    build_servo_packet,
    encode_state,
    parse_like_sitl,
    parse_servo_packet,
)

STATE = PhysicsState(12.345, (0.01, -0.02, 0.03), (0.1, -0.2, -9.80665), (1.5, -2.25, -0.75),
                     (0.3, 0.0, -0.1), (0.9998, 0.01, -0.015, 0.005))


def _sitl_struct_16(frame_rate: int, frame_count: int, pwm: list[int]) -> bytes:
    """servo_packet_16 as the C compiler lays it out: uint16 magic, uint16 frame_rate,
    uint32 frame_count, uint16 pwm[16], little-endian, no padding (offsets 0, 2, 4, 8)."""
    out = bytearray(40)
    out[0:2] = MAGIC_16.to_bytes(2, "little")
    out[2:4] = frame_rate.to_bytes(2, "little")
    out[4:8] = frame_count.to_bytes(4, "little")
    for i, v in enumerate(pwm):
        out[8 + 2 * i: 10 + 2 * i] = v.to_bytes(2, "little")
    return bytes(out)


def test_sizes_and_magics():
    assert (SIZE_16, SIZE_32) == (40, 72)
    assert (MAGIC_16, MAGIC_32) == (18458, 29569)


def test_parse_16_channels_exact_layout():
    pwm = [1000 + 37 * i for i in range(16)]
    data = _sitl_struct_16(1200, 0x01020304, pwm)
    pkt = parse_servo_packet(data)
    assert pkt.magic == MAGIC_16 and pkt.frame_rate_hz == 1200 and pkt.frame_count == 0x01020304
    assert pkt.pwm_us == tuple(pwm) and pkt.channels == 16
    assert build_servo_packet(0x01020304, pwm, 1200) == data


def test_parse_32_channels():
    pwm = [1100 + i for i in range(32)]
    data = struct.pack("<HHI32H", MAGIC_32, 400, 77, *pwm)
    pkt = parse_servo_packet(data)
    assert pkt.channels == 32 and pkt.pwm_us == tuple(pwm) and pkt.frame_rate_hz == 400
    assert build_servo_packet(77, pwm, 400) == data
    assert data[8:10] == (1100).to_bytes(2, "little")


@pytest.mark.parametrize("data, match", [
    (b"", "0 bytes"),
    (b"\x1aH" + bytes(30), "32 bytes"),
    (struct.pack("<HHI16H", 12345, 1200, 1, *([1500] * 16)), "magic 12345"),
    (struct.pack("<HHI32H", MAGIC_16, 1200, 1, *([1500] * 32)), "expected 29569"),
    (b"\n{\"timestamp\":1}\n", "bytes"),
])
def test_bad_datagrams_are_rejected(data, match):
    with pytest.raises(ProtocolError, match=match):
        parse_servo_packet(data)


def test_build_rejects_other_channel_counts():
    with pytest.raises(ValueError):
        build_servo_packet(1, [1500] * 8)


def test_reply_is_compact_framed_and_valid_json():
    data = encode_state(STATE)
    text = data.decode("ascii")
    assert text.startswith("\n{") and text.endswith("}\n")
    assert ": " not in text and ", " not in text and " " not in text
    obj = json.loads(text)
    assert obj["timestamp"] == 12.345
    assert obj["imu"] == {"gyro": [0.01, -0.02, 0.03], "accel_body": [0.1, -0.2, -9.80665]}
    assert obj["position"] == [1.5, -2.25, -0.75] and obj["velocity"] == [0.3, 0.0, -0.1]
    assert obj["quaternion"] == [0.9998, 0.01, -0.015, 0.005]
    assert "rng_1" not in obj and "no_time_sync" not in obj


def test_reply_parses_the_way_sitl_parses_it():
    got = parse_like_sitl(encode_state(STATE))
    assert got["timestamp"] == pytest.approx(12.345)
    assert got["imu.gyro"] == pytest.approx((0.01, -0.02, 0.03))
    assert got["imu.accel_body"] == pytest.approx((0.1, -0.2, -9.80665))
    assert got["position"] == pytest.approx((1.5, -2.25, -0.75))
    assert got["velocity"] == pytest.approx((0.3, 0.0, -0.1))
    assert got["quaternion"] == pytest.approx((0.9998, 0.01, -0.015, 0.005))
    required = {(f"{s}.{k}" if s else k) for s, k, _, req in KEYTABLE if req}
    assert required <= set(got)


def test_optional_fields_rangefinder_and_time_sync():
    s = replace(STATE, rangefinder_m=1.25, no_time_sync=True)
    got = parse_like_sitl(encode_state(s))
    assert got["rng_1"] == pytest.approx(1.25) and got["no_time_sync"] == 1.0


def test_tiny_and_large_numbers_survive_sitl_parsing():
    s = PhysicsState(1e6 + 0.5, (1e-9, -3e-7, 0.0), (0.0, 0.0, -9.8), (1e-5, 0.0, 0.0),
                     (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0))
    text = encode_state(s).decode()
    assert "1e-09" in text  # repr's exponent form, read by atof / sscanf %f
    got = parse_like_sitl(text.encode())
    assert got["imu.gyro"] == pytest.approx((1e-9, -3e-7, 0.0))
    assert got["timestamp"] == 1e6 + 0.5


def test_the_emulated_parser_rejects_what_sitl_rejects():
    """Faithfulness of parse_like_sitl: a space after the colon breaks SITL's vector parsing,
    a missing required key or attitude is an error."""
    spaced = "\n" + json.dumps(json.loads(encode_state(STATE))) + "\n"
    with pytest.raises(ValueError, match="parse vector"):
        parse_like_sitl(spaced.encode())
    head = '\n{"timestamp":1.0,"imu":{"gyro":[0,0,0],"accel_body":[0,0,-9.8]},"position":[0,0,0],'
    no_vel = head + '"quaternion":[1,0,0,0]}\n'
    with pytest.raises(ValueError, match="velocity"):
        parse_like_sitl(no_vel.encode())
    no_att = head + '"velocity":[0,0,0]}\n'
    with pytest.raises(ValueError, match="attitude or quaternion"):
        parse_like_sitl(no_att.encode())
    with pytest.raises(ValueError, match="newlines"):
        parse_like_sitl(encode_state(STATE).strip())


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_values_are_never_sent(bad):
    s = PhysicsState(1.0, (0.0, bad, 0.0), (0.0, 0.0, -9.8), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
                     (1.0, 0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="non-finite"):
        encode_state(s)
