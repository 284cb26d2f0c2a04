"""Campaigns on real Dask clusters: a LocalCluster of two worker processes, and a separately started
``dask scheduler`` + ``dask worker`` on this machine. The flights are real lockstep flights, made
short (3 s of following, 160x120 camera)."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from groundstation.campaign import execute, read_results
from groundstation.cli.campaign_flight import RunTimeout, fly_lockstep
from groundstation.cli.main import main
from groundstation.config import load_scenario

# about 50 s for the file on two idle cores; the limit leaves room for a machine loaded many times over
pytestmark = [pytest.mark.slow, pytest.mark.timeout(900)]

ROOT = Path(__file__).resolve().parents[2]
# the engine is under test, not the flight: no latency excitation before engage (3.5 s more each)
SHORT = ('set = ["flight.follow_time_s=3", "flight.settle_s=0.5", "camera.width_px=160", '
         '"camera.height_px=120", "flight.excite_before_engage=false"]\n')


def _spec(tmp_path: Path, axes: str, name: str = "t") -> Path:
    p = tmp_path / f"{name}.toml"
    p.write_text(f'name = "{name}"\nscenario = "paper-experiment"\ntimeout_s = 600\n{SHORT}{axes}')
    return p


def test_four_runs_on_two_local_workers_with_a_failure_then_resume(tmp_path, capsys):
    """2 seeds x (the simulator's camera, a camera file that does not exist): two flights and two
    runs that raise in the worker; each is a row, and --resume runs only what has no row."""
    spec = _spec(tmp_path, '[[axis]]\nkey = "sim.seed"\nvalues = [1, 2]\n'
                           '[[axis]]\nkey = "sim.camera.file"\nvalues = ["", "no-such-camera.toml"]\n')
    out = tmp_path / "out"
    assert main(["campaign", str(spec), "--workers", "2", "--out", str(out), "--no-progress"]) == 0
    rows = {r["index"]: r for r in pq.read_table(out / "results.parquet").to_pylist()}
    assert sorted(rows) == [0, 1, 2, 3]
    for i in (0, 2):  # flown
        r = rows[i]
        assert r["error"] == "" and r["exit_reason"] == "completed" and r["collided"] is False
        assert r["outcome"] in ("completed", "oscillating") and r["following_s"] > 2.5
        assert r["wall_s"] > 0 and r["worker"].startswith("tcp://") and r["frames_processed"] > 50
    assert rows[0]["sim.seed"] == 1 and rows[2]["sim.seed"] == 2 and rows[0]["seed"] == 1
    for i in (1, 3):  # failed in the worker: a row with the error, the campaign went on
        assert rows[i]["outcome"] == "error" and "no-such-camera.toml: no such file" in rows[i]["error"]
        assert rows[i]["exit_reason"] is None
    capsys.readouterr()

    # a second run without --resume is refused; with it nothing is redone
    assert main(["campaign", str(spec), "--workers", "2", "--out", str(out), "--no-progress"]) == 2
    stamps = {p.name: p.stat().st_mtime_ns for p in (out / "runs").glob("*.parquet")}
    assert main(["campaign", str(spec), "--out", str(out), "--resume", "--no-progress"]) == 0
    assert "4 runs (4 already done)" in capsys.readouterr().out
    assert {p.name: p.stat().st_mtime_ns for p in (out / "runs").glob("*.parquet")} == stamps

    # an interrupted campaign lost a run (here: its row removed): --resume runs that one only
    (out / "runs" / f"{rows[3]['key']}.parquet").unlink()
    (out / "results.parquet").unlink()
    assert main(["campaign", str(spec), "--workers", "1", "--out", str(out), "--resume",
                 "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "4 runs (3 already done)" in text and "1 runs in" in text
    assert read_results(out).num_rows == 4


def test_a_run_past_its_time_limit_is_an_error_row():
    cfg = load_scenario("paper-experiment", ["camera.width_px=160", "camera.height_px=120"])
    with pytest.raises(RunTimeout, match="timed out after 0.2 s"):
        fly_lockstep(cfg, 0.2)
    res = execute(fly_lockstep, cfg, 0.2)  # what a worker returns for the row
    assert res["report"] is None and res["error"].startswith("RunTimeout: timed out after 0.2 s")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_port(port: int, deadline_s: float) -> None:
    t_end = time.monotonic() + deadline_s
    while time.monotonic() < t_end:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.2)
    raise AssertionError(f"nothing listens on {port} after {deadline_s} s")


def test_the_same_command_on_a_separately_started_scheduler_and_worker(tmp_path, capsys):
    port, wport = _free_port(), _free_port()
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    procs = []
    try:
        procs.append(subprocess.Popen(
            [sys.executable, "-m", "dask", "scheduler", "--host", "127.0.0.1", "--port", str(port),
             "--no-dashboard"], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        _wait_port(port, 120.0)
        procs.append(subprocess.Popen(
            [sys.executable, "-m", "dask", "worker", f"tcp://127.0.0.1:{port}", "--nthreads", "1",
             "--nworkers", "1", "--host", "127.0.0.1", "--worker-port", str(wport), "--no-dashboard",
             "--no-nanny"], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        _wait_port(wport, 120.0)
        spec = _spec(tmp_path, '[[axis]]\nkey = "sim.seed"\nvalues = [3]\n', name="remote")
        out = tmp_path / "out"
        assert main(["campaign", str(spec), "--scheduler", f"tcp://127.0.0.1:{port}", "--out", str(out),
                     "--no-progress"]) == 0
        assert f"cluster: tcp://127.0.0.1:{port}" in capsys.readouterr().out
        (row,) = read_results(out).to_pylist()
        assert row["worker"] == f"tcp://127.0.0.1:{wport}"  # flown by the separately started worker
        assert row["error"] == "" and row["exit_reason"] == "completed" and row["seed"] == 3
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
    for p_ in (port, wport):  # the scheduler and the worker are gone: nothing listens any more
        with socket.socket() as s:
            assert s.connect_ex(("127.0.0.1", p_)) != 0
