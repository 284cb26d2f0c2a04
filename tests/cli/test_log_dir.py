"""The flight log through the real CLI (issue 12 §6): a bad ``--log-dir`` is exit code 2 with the
reason and no traceback; a disk that fills up mid-flight (RLIMIT_FSIZE) leaves the flight flying and
the loss visible in the terminal, the summary and the report; no secret in the log's config."""

from __future__ import annotations

import json
import os
import resource
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from groundstation.logs.recorder import read_signals

ROOT = Path(__file__).resolve().parents[2]
TOKEN = "tok-cli-5e1b77-secret"


def _gs(*args: str, timeout_s: float = 120.0, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "groundstation.cli", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout_s, **kw)


def _sim_with_log_dir(log_dir: Path, *extra: str) -> subprocess.CompletedProcess:
    return _gs("sim", "--scenario", "flat", "--lockstep", "--duration", "1", "--log-dir", str(log_dir),
               *extra)


def _refused(p: subprocess.CompletedProcess, reason: str) -> None:
    assert p.returncode == 2, p.stdout + p.stderr
    assert "--log-dir" in p.stderr and reason in p.stderr, p.stderr
    assert "Traceback" not in p.stderr + p.stdout


def test_log_dir_that_is_a_file(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    _refused(_sim_with_log_dir(f), "is not a folder")


def test_log_dir_that_cannot_be_created(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    _refused(_sim_with_log_dir(f / "logs"), "cannot be created")


@pytest.fixture
def read_only_dir(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    if os.geteuid() != 0:
        ro.chmod(0o555)
        yield ro
        ro.chmod(0o755)
        return
    # root writes through permission bits: a read-only mount instead
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "ro,size=1m", "tmpfs", str(ro)],
                      capture_output=True).returncode != 0:
        pytest.skip("root without mount(8): no read-only folder to try")
    try:
        yield ro
    finally:
        subprocess.run(["umount", str(ro)], capture_output=True)


def test_read_only_log_dir(read_only_dir):
    _refused(_sim_with_log_dir(read_only_dir), "is not writable")


def test_too_little_free_space(tmp_path):
    _refused(_sim_with_log_dir(tmp_path / "logs", "--set", "flight.log_min_free_mb=1e7"),
             "flight.log_min_free_mb")


def _small_files(limit_b: int):
    def pre() -> None:  # the disk is full for any file past limit_b: EFBIG instead of SIGXFSZ
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit_b, limit_b))
    return pre


@pytest.mark.slow
def test_disk_full_mid_flight_the_flight_goes_on_and_the_loss_shows(tmp_path):
    logs, report = tmp_path / "logs", tmp_path / "report.json"
    p = _gs("sim", "--scenario", "flat", "--lockstep", "--log-dir", str(logs), "--report", str(report),
            "--set", "flight.follow_time_s=5", "--set", "flight.excite_before_engage=false",
            "--set", f"web.token={TOKEN}",
            timeout_s=600.0, preexec_fn=_small_files(300_000))
    out = p.stdout + p.stderr
    assert "Traceback" not in out
    assert p.returncode == 0, out  # the plan flew to the end
    assert "[PASS] flight log" in p.stdout  # checked before arming
    rep = json.loads(report.read_text())
    assert rep["exit_reason"] == "completed"
    fl = rep["flight_log"]
    assert fl["ok"] is False and fl["write_errors"] > 0 and "File too large" in fl["last_error"]
    assert "FLIGHT LOG INCOMPLETE" in p.stdout
    failed = [ln for ln in p.stderr.splitlines() if "write failed" in ln]
    assert failed and len(failed) == len({ln.split("write failed", 1)[1] for ln in failed}) <= 4
    (run,) = [d for d in logs.iterdir() if d.is_dir()]
    recs = read_signals(run)  # readable up to the fault
    assert recs and recs[0]["type"] == "start"
    assert (run / "signals.jsonl").stat().st_size <= 300_000
    config = (run / "config.toml").read_text()
    assert TOKEN not in config and "web.token" in config
