"""`groundstation export LOGDIR --mcap OUT`: a recorded lockstep flight (tests/data/replay-video-cut:
video, flow, estimates, commands, the video-cut failsafe, tlog) read back with mcap's own reader."""

from __future__ import annotations

import base64
import dataclasses
import json
import shutil
from collections import Counter
from pathlib import Path

import cv2
import numpy as np
import pytest
from mcap.reader import make_reader
from pymavlink import mavutil

from groundstation.cli.main import main
from groundstation.logs.foxglove import flow_annotations
from groundstation.logs.mcap_export import ExportError, export_mcap
from groundstation.logs.recorder import read_frames, read_signals
from groundstation.logs.serialize import TRACKS_LOGGED, flow_tracks
from tests.vision.synth import flow_measurement

LOG = Path(__file__).resolve().parents[1] / "data" / "replay-video-cut"


def _source_counts(folder: Path) -> Counter[str]:
    """What the export must hold, counted from the log's own files."""
    want: Counter[str] = Counter()
    for r in read_signals(folder):
        want["/sample/" + r["sample"]["stype"] if r["type"] == "sample" else "/" + r["type"]] += 1
        if r["type"] == "flow":
            want["/camera/flow"] += 1
    want["/camera/image"] = len(read_frames(folder))
    m = mavutil.mavlink_connection(str(folder / "flight.tlog"))
    while (msg := m.recv_match()) is not None:
        want["/mavlink/" + msg.get_type()] += 1
    m.close()
    return want


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    out = tmp_path_factory.mktemp("mcap") / "flight.mcap"
    assert main(["export", str(LOG), "--mcap", str(out)]) == 0
    with open(out, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        msgs = [(ch.topic, sch.name if sch else "", m.log_time, json.loads(m.data))
                for sch, ch, m in reader.iter_messages(log_time_order=False)]
        meta = {r.name: dict(r.metadata) for r in reader.iter_metadata()}
        att = [a.name for a in reader.iter_attachments()]
    return out, summary, msgs, meta, att


def test_topics_and_counts_are_the_logs(exported):
    _, summary, msgs, _, _ = exported
    want = _source_counts(LOG)
    got = Counter(topic for topic, *_ in msgs)
    assert got == want
    assert summary.statistics.message_count == sum(want.values())
    for topic in ("/estimate", "/command", "/health", "/truth", "/flow", "/failsafe",
                  "/sample/imu", "/mavlink/SET_ATTITUDE_TARGET", "/mavlink/ATTITUDE"):
        assert got[topic] > 0, topic
    schemas = {topic: schema for topic, schema, *_ in msgs}
    assert schemas["/camera/image"] == "foxglove.CompressedImage"
    assert schemas["/camera/flow"] == "foxglove.ImageAnnotations"


def test_times_are_the_logs_clock_in_order_and_within_its_span(exported):
    _, summary, msgs, meta, _ = exported
    times = [t for _, _, t, _ in msgs]
    assert times == sorted(times)  # written in log-time order
    # the tlog's Unix times were moved onto the log clock: a message and its sample coincide
    assert meta["groundstation"]["tlog_clock_alignment"] == "attitude"
    offset = float(meta["groundstation"]["tlog_unix_minus_log_s"])
    m = mavutil.mavlink_connection(str(LOG / "flight.tlog"))
    tlog = []
    while (msg := m.recv_match()) is not None:
        tlog.append(msg._timestamp - offset)
    m.close()
    src = [r["t"] for r in read_signals(LOG)] + [r.t_recv_s for r in read_frames(LOG)] + tlog
    assert times[0] == pytest.approx(min(src) * 1e9, abs=1e3)
    assert times[-1] == pytest.approx(max(src) * 1e9, abs=1e3)
    assert 0.0 <= min(tlog) and max(tlog) <= max(src)  # the link log sits within the flight's
    att_mav = [t for topic, _, t, _ in msgs if topic == "/mavlink/ATTITUDE"]
    att_smp = [t for topic, _, t, _ in msgs if topic == "/sample/attitude"]
    assert max(abs(a - b) for a, b in zip(att_mav, att_smp, strict=True)) <= 1000  # 1 µs
    cmds = [t for topic, _, t, _ in msgs if topic == "/command"]
    sent = [t for topic, _, t, _ in msgs if topic == "/mavlink/SET_ATTITUDE_TARGET"]
    # each command went out as a target when it was logged (tlog times are whole µs)
    assert len(cmds) == len(sent)
    assert all(-1000 <= s - c < 50e6 for c, s in zip(cmds, sent, strict=True))


def test_frames_are_jpeg_stamped_with_their_capture_time_and_the_flow_sits_on_them(exported):
    _, _, msgs, _, att = exported
    rows = read_frames(LOG)
    images = [(t, d) for topic, _, t, d in msgs if topic == "/camera/image"]
    for row, (t, d) in zip(rows, images, strict=True):
        assert t == round(row.t_recv_s * 1e9)
        assert d["timestamp"]["sec"] * 10**9 + d["timestamp"]["nsec"] == round(row.t_capture_s * 1e9)
    img = cv2.imdecode(np.frombuffer(base64.b64decode(images[50][1]["data"]), np.uint8),
                       cv2.IMREAD_UNCHANGED)
    assert images[50][1]["format"] == "jpeg" and img.shape[:2] == (120, 160)
    stamps = {json.dumps(d["timestamp"]) for _, (_, d) in zip(rows, images, strict=True)}
    flows = [d for topic, _, _, d in msgs if topic == "/camera/flow"]
    # every annotation carries the timestamp of a frame (Foxglove draws it over that frame)
    assert all(json.dumps(f["texts"][0]["timestamp"]) in stamps for f in flows)
    assert sum("ok" in f["texts"][0]["text"] for f in flows) > 250
    assert att == ["config.toml"]


def test_flow_tracks_are_logged_subsampled_and_drawn_as_segments():
    m = flow_measurement(1.0, np.zeros(3), np.eye(3) * 1e-6, np.eye(3))
    n = 100
    uv0 = np.column_stack([np.arange(n) * 1.0, np.arange(n) * 0.5])
    m = dataclasses.replace(m, uv0_px=uv0, uv1_px=uv0 + [1.234, -0.56],
                            inlier_px=np.arange(n) % 3 != 0)
    tracks = flow_tracks(m)
    assert len(tracks) == TRACKS_LOGGED
    kept = {int(r[0]) for r in tracks}
    assert all(i % 3 != 0 for i in kept) and 1 in kept and 98 in kept  # inliers, first to last
    assert tracks[0] == [1.0, 0.5, 2.2, -0.1]  # rounded to 0.1 px
    ann = flow_annotations(2_500_000_000, {"ok": True, "status": "ok", "inliers": 66,
                                           "tracks_px": tracks})
    seg, ends = ann["points"]
    assert seg["type"] == 4 and len(seg["points"]) == 2 * TRACKS_LOGGED
    assert ends["type"] == 1 and ends["points"][0] == {"x": 2.2, "y": -0.1}
    assert seg["timestamp"] == {"sec": 2, "nsec": 500_000_000}


def test_not_a_log_and_bad_quality_are_clear_errors(tmp_path, capsys):
    with pytest.raises(ExportError, match="not a flight log"):
        export_mcap(tmp_path, tmp_path / "x.mcap")
    assert main(["export", str(tmp_path), "--mcap", str(tmp_path / "x.mcap")]) == 2
    assert "not a flight log" in capsys.readouterr().err
    with pytest.raises(ExportError, match="1..100"):
        export_mcap(LOG, tmp_path / "x.mcap", jpeg_quality=0)


def test_a_log_without_tlog_or_video_still_exports(tmp_path):
    folder = tmp_path / "log"
    folder.mkdir()
    shutil.copy(LOG / "signals.jsonl", folder)
    res = export_mcap(folder, tmp_path / "s.mcap")
    assert res.clock_alignment == "none" and not any(t.startswith("/mavlink/") for t in res.counts)
    assert "/camera/image" not in res.counts and res.counts["/estimate"] == 334
