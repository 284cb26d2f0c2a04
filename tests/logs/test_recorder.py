"""The flight recorder under faults (issue 12 §6): a failed write costs its record only and shows at
once, the loop never waits, close() is bounded and says what was lost, fsync at close and while
writing, secrets never reach the log."""

from __future__ import annotations

import dataclasses
import logging
import os
import threading
import time
from pathlib import Path

import numpy as np

from groundstation.config import build_config, load_config
from groundstation.config.spec import is_secret, param, secret_keys, to_dict
from groundstation.flight.preflight import flight_log_check
from groundstation.flight.records import LogHealth
from groundstation.logs.recorder import FlightRecorder, config_text, read_frames, read_signals
from groundstation.logs.report import flight_log_summary
from groundstation.ports import VideoFrame
from tests.logs.faultyfiles import FullDisk, Stuck

TOKEN = "tok-4f1c9a-very-secret"


def _cfg(**web):
    return build_config({"web": {"token": TOKEN, **web}})


def _wait(pred, timeout_s: float = 20.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.01)
    return pred()


def test_a_failed_write_costs_its_record_and_shows_at_once(tmp_path, caplog):
    rec = FlightRecorder(tmp_path / "run", _cfg(), 0.0)
    try:
        rec.event("before", 1.0)
        assert _wait(lambda: rec.health().records_written >= 1)
        real = rec._signals
        rec._signals = FullDisk(real)  # the disk fills up mid-flight
        with caplog.at_level(logging.ERROR, logger="groundstation.logs.recorder"):
            for k in range(5):
                rec.event("lost", 2.0 + k)
            assert _wait(lambda: rec.health().write_errors >= 5)
        h = rec.health()
        assert h.write_errors == 5 and not h.ok and h.records_lost == 5
        assert "signals.jsonl" in h.last_error and "No space" in h.last_error
        errors = [r for r in caplog.records if "write failed" in r.getMessage()]
        assert len(errors) == 1  # once per kind of error, counted after that
        assert rec._thread.is_alive()  # the writer survived
        rec._signals = real  # space again: the log goes on
        rec.event("after", 9.0)
        assert _wait(lambda: rec.health().records_written >= 2)
    finally:
        final = rec.close(timeout_s=10.0)
    assert final.write_errors == 5 and final.records_not_written == 0
    kinds = [r["type"] for r in read_signals(tmp_path / "run")]
    assert kinds == ["before", "after"]


def test_the_loop_never_waits_and_overflow_is_counted(tmp_path):
    release = threading.Event()
    rec = FlightRecorder(tmp_path / "run", _cfg(), 0.0, max_queued=10)
    stuck = Stuck(rec._signals, release)
    rec._signals = stuck
    try:
        rec.event("first", 0.0)
        assert stuck.entered.wait(20.0)
        t0 = time.monotonic()
        for k in range(200):
            rec.event("e", float(k))
        assert time.monotonic() - t0 < 5.0  # generous: it is 200 put_nowait calls
        h = rec.health()
        assert h.records_dropped == 190 and h.queued == 10
    finally:
        release.set()
        rec.close(timeout_s=10.0)


def test_images_held_in_memory_are_bounded(tmp_path):
    release = threading.Event()
    rec = FlightRecorder(tmp_path / "run", _cfg(), 0.0, max_queued_frames=3)
    stuck = Stuck(rec._signals, release)
    rec._signals = stuck
    try:
        rec.event("first", 0.0)
        assert stuck.entered.wait(20.0)
        img = np.zeros((48, 64), np.uint8)
        for k in range(10):
            rec.frame(VideoFrame(seq=k, t_recv_s=float(k), image=img), float(k))
        assert rec.health().records_dropped == 7
    finally:
        release.set()
        h = rec.close(timeout_s=10.0)
    assert h.records_written == 4 and len(read_frames(tmp_path / "run")) == 3


def test_close_with_a_stuck_writer_returns_within_its_bound(tmp_path, caplog):
    release = threading.Event()
    rec = FlightRecorder(tmp_path / "run", _cfg(), 0.0)
    stuck = Stuck(rec._signals, release)
    rec._signals = stuck
    try:
        rec.event("stuck", 0.0)
        assert stuck.entered.wait(20.0)
        for k in range(20):
            rec.event("queued", float(k))
        t0 = time.monotonic()
        with caplog.at_level(logging.ERROR, logger="groundstation.logs.recorder"):
            h = rec.close(timeout_s=0.5)
        assert time.monotonic() - t0 < 5.0  # 0.5 s and a busy machine's slack, not forever
        assert h.records_not_written == 21 and h.closed and not h.ok
        assert any("21 records not written" in r.getMessage() for r in caplog.records)
        rec.event("late", 1.0)  # after close: refused and counted, never blocking
        assert rec.health().records_dropped == 1
    finally:
        release.set()
        rec._thread.join(10.0)
    assert not rec._thread.is_alive()  # once released it closes its files and ends


def test_fsync_at_close_and_while_writing(tmp_path, monkeypatch):
    synced: list[tuple[float, int]] = []
    real_fsync = os.fsync

    def counting(fd):
        synced.append((time.monotonic(), fd))
        real_fsync(fd)

    monkeypatch.setattr(os, "fsync", counting)
    rec = FlightRecorder(tmp_path / "run", _cfg(), 0.0, fsync_interval_s=0.2, poll_interval_s=0.05)
    signals_fd = rec._signals.fileno()
    img = np.random.default_rng(0).integers(0, 255, (120, 160), dtype=np.uint8)
    t_end = time.monotonic() + 1.5
    k = 0
    while time.monotonic() < t_end:
        rec.event("e", float(k))
        rec.frame(VideoFrame(seq=k, t_recv_s=float(k), image=img), float(k))
        k += 1
        time.sleep(0.02)
    assert _wait(lambda: sum(1 for _, fd in synced if fd == signals_fd) >= 2)  # periodic, not only at close
    n_before = len([s for s in synced if s[1] == signals_fd])
    h = rec.close(timeout_s=10.0)
    assert h.ok, h.text()
    assert len([s for s in synced if s[1] == signals_fd]) == n_before + 1  # and at close
    assert len(synced) - n_before >= 4  # the three files and the video (and the folder)


def test_a_full_video_file_is_a_write_error(tmp_path):
    """OpenCV's writer reports nothing: a video that stops growing while frames go in counts."""
    rec = FlightRecorder(tmp_path / "run", _cfg(), 0.0, fsync_interval_s=0.1, poll_interval_s=0.05)
    img = np.random.default_rng(1).integers(0, 255, (120, 160), dtype=np.uint8)
    rec.frame(VideoFrame(seq=0, t_recv_s=0.0, image=img), 0.0)
    assert _wait(lambda: rec.frames_written == 1)
    rec._video_size_at_check = 10**12  # as if the file had stopped growing at its current size
    for k in range(1, 40):
        rec.frame(VideoFrame(seq=k, t_recv_s=float(k), image=img), float(k))
        time.sleep(0.005)
    assert _wait(lambda: rec.health().write_errors > 0)
    assert "video.mkv" in (rec.health().last_error or "")
    rec.close(timeout_s=10.0)


def test_the_token_never_reaches_the_log(tmp_path):
    cfg = _cfg(host="0.0.0.0")
    rec = FlightRecorder(tmp_path / "run", cfg, 0.0)
    rec.close()
    text = (tmp_path / "run" / "config.toml").read_text()
    assert TOKEN not in text and "web.token" in text.splitlines()[0]
    back = load_config(tmp_path / "run" / "config.toml")  # still loads: the token has to be given again
    assert back.web.token == "" and back.web.host == "0.0.0.0" and back.control == cfg.control
    assert TOKEN not in config_text(cfg) and TOKEN in str(to_dict(cfg))


def test_secret_fields_by_declaration_and_by_name():
    @dataclasses.dataclass(frozen=True)
    class Link:
        signing_key: str = param("")
        signing_key_file: str = param("")
        key_file_path: str = param("")
        passphrase: str = param("")
        api_token: str = param("")
        pin: str = param("", secret=True)
        token_bucket_size: int = param(4)
        rate_hz: float = param(1.0)

    @dataclasses.dataclass(frozen=True)
    class Root:
        link: Link = param(Link())

    secret = {f.name for f in dataclasses.fields(Link) if is_secret(f)}
    assert secret == {"signing_key", "passphrase", "api_token", "pin"}
    assert "signing_key_file" not in secret and "rate_hz" not in secret  # a path is not a secret
    r = Root(Link(signing_key="00ff", signing_key_file="/k/key", pin="1234"))
    assert secret_keys(r) == ["link.signing_key", "link.pin"]
    out = to_dict(r, secrets=False)["link"]
    assert "signing_key" not in out and "pin" not in out and out["signing_key_file"] == "/k/key"


def test_flight_log_pre_flight_check():
    cfg = build_config({"flight": {"log_min_free_mb": 100.0}})
    assert flight_log_check(LogHealth(free_bytes=500_000_000), cfg).ok
    low = flight_log_check(LogHealth(free_bytes=50_000_000), cfg)
    assert not low.ok and "log_min_free_mb" in low.detail and low.critical
    bad = flight_log_check(LogHealth(write_errors=3, last_error="signals.jsonl: [Errno 28] No space",
                                     free_bytes=500_000_000), cfg)
    assert not bad.ok and "No space" in bad.detail


def test_the_report_says_what_the_log_lost():
    h = LogHealth(records_written=10, write_errors=2, records_dropped=1, last_error="x: boom")
    s = flight_log_summary(h)
    assert s["ok"] is False and s["write_errors"] == 2 and s["records_dropped"] == 1
    assert s["last_error"] == "x: boom"


def test_a_torn_line_is_skipped_and_the_log_goes_on(tmp_path: Path):
    (tmp_path / "signals.jsonl").write_text('{"type":"a"}\n{"type":"b","t":1.\n{"type":"c"}\n')
    assert [r["type"] for r in read_signals(tmp_path)] == ["a", "c"]


def test_a_secret_override_is_known_as_one():
    from groundstation.config import Config
    from groundstation.config.spec import is_secret_key

    assert is_secret_key(Config, "web.token")
    assert not is_secret_key(Config, "web.host") and not is_secret_key(Config, "control.kp")
    assert not is_secret_key(Config, "nope.token") and not is_secret_key(Config, "web.token.x")


def test_a_resolution_change_starts_a_new_video_segment_and_replay_reads_every_frame(tmp_path):
    """The camera changes its size mid-flight: each size goes to its own file, every row has its
    frame (the first version wrote 61 rows for 25 frames), and the replay's reader finds each one."""
    from groundstation.logs.replay import _Frames

    rng = np.random.default_rng(3)
    sizes = [(48, 64), (60, 80), (48, 64, 3)]
    images = [rng.integers(0, 256, size=sh, dtype=np.uint8) for sh in sizes for _ in range(5)]
    rec = FlightRecorder(tmp_path / "run", _cfg(), 0.0)
    for k, img in enumerate(images):
        rec.frame(VideoFrame(seq=100 + k, t_recv_s=float(k), image=img), float(k) - 0.05)
    h = rec.close(timeout_s=20.0)
    assert h.ok, h.text()
    rows = read_frames(tmp_path / "run")
    assert [r.file for r in rows] == ["video.mkv"] * 5 + ["video-1.mkv"] * 5 + ["video-2.mkv"] * 5
    assert [r.file_index for r in rows] == list(range(5)) * 3
    segs = [r for r in read_signals(tmp_path / "run") if r["type"] == "video_segment"]
    assert [(s["file"], s["t"], s["shape"]) for s in segs] == [("video-1.mkv", 5.0, [60, 80]),
                                                             ("video-2.mkv", 10.0, [48, 64, 3])]
    frames = _Frames(tmp_path / "run")
    try:
        for k in (0, 4, 5, 9, 12, 14):  # in order, skipping some, across the segments
            fr = frames.get(100 + k)
            assert fr is not None and fr.t_recv_s == float(k)
            assert np.array_equal(fr.image, images[k])  # FFV1 is lossless
    finally:
        frames.close()
