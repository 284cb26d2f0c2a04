"""Launching and always stopping arducopter, with a stand-in binary that behaves like SITL's
start-up (a real subprocess listening on the MAVLink TCP port), and the parameter file."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from drivers.sitl.mixer import MotorCurve, read_parm_file
from drivers.sitl.physics import SitlModel
from drivers.sitl.process import (
    DEFAULT_PARM,
    ArduPilotOptions,
    ArduPilotProcess,
    SitlError,
    free_instance,
    port_free,
    write_defaults,
)

FAKE = textwrap.dedent("""\
    #!{python}
    # stand-in for arducopter: listens on 5760 + 10 N like SITL and idles
    import signal, socket, sys, time
    args = sys.argv[1:]
    inst = int(next(a for a in args if a.startswith("-I"))[2:])
    print("fake arducopter", " ".join(args), flush=True)
    if "--fake-exit" in args:
        print("bad model", flush=True)
        sys.exit(3)
    if "--fake-ignore-term" in args:
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
    if "--fake-no-port" not in args:
        s = socket.socket()
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind(("127.0.0.1", 5760 + 10 * inst))
        s.listen(1)
        print("Waiting for connection ....", flush=True)
    while True:
        time.sleep(0.1)
""")


@pytest.fixture
def fake_binary(tmp_path: Path) -> Path:
    p = tmp_path / "arducopter"
    p.write_text(FAKE.format(python=sys.executable))
    p.chmod(0o755)
    return p


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie of ours counts as gone
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split()[2] != "Z"
    except OSError:
        return False


def test_parm_file_matches_the_model():
    params = read_parm_file(DEFAULT_PARM.read_text())
    assert params["FRAME_CLASS"] == 1 and params["FRAME_TYPE"] == 1
    assert params["GUID_OPTIONS"] == 8
    assert 0.3 <= params["GUID_TIMEOUT"] <= 3.0
    assert params["FS_GCS_ENABLE"] == 5 and params["FLTMODE_CH"] == 0
    assert params["MOT_BAT_VOLT_MAX"] == 0  # no voltage compensation: the model has none
    # the model's thrust curve is read from this file; it must be ArduPilot's defaults we assume
    assert MotorCurve.from_params(params) == SitlModel().curve
    # MOT_THST_HOVER is the X4-flyer's true hover thrust
    from groundstation.config import load_config

    assert params["MOT_THST_HOVER"] == load_config(None).sim.vehicle.hover_throttle


def test_every_parm_line_is_commented():
    for line in DEFAULT_PARM.read_text().splitlines():
        if line.strip() and not line.startswith("#"):
            name, value, *rest = line.split()
            assert rest and rest[0] == "#" and len(" ".join(rest[1:])) > 3, line
            float(value)


def test_write_defaults_appends_run_lines(tmp_path):
    out = write_defaults(DEFAULT_PARM, {"MOT_THST_HOVER": 0.39, "SERVO_32_ENABLE": 1.0},
                         tmp_path / "d.parm")
    params = read_parm_file(out.read_text())
    assert params["MOT_THST_HOVER"] == 0.39 and params["SERVO_32_ENABLE"] == 1.0
    assert out.read_text().rstrip().endswith("SERVO_32_ENABLE 1")


def test_start_waits_for_the_port_and_stop_terminates(fake_binary, tmp_path):
    inst = free_instance(30)
    ap = ArduPilotProcess(ArduPilotOptions(fake_binary, instance=inst, log_dir=tmp_path / "log",
                                           home="1,2,3,4", extra_params={"X_PARAM": 2.0}))
    with ap:
        assert ap.running and ap.mavlink_url == f"tcp:127.0.0.1:{5760 + 10 * inst}"
        assert ap.json_port == 9002 + 10 * inst
        assert not port_free(5760 + 10 * inst)
        workdir = ap.workdir
        assert workdir is not None and (workdir / "defaults.parm").exists()
        pid = ap.proc.pid
    assert not _alive(pid) and ap.returncode == -signal.SIGTERM and not ap.killed
    assert not workdir.exists()
    out = (tmp_path / "log" / "arducopter.log").read_text()
    assert f"--model JSON:127.0.0.1 --speedup 1 -I{inst} --defaults" in out
    assert "-w --home 1,2,3,4" in out
    assert "X_PARAM 2" in (tmp_path / "log" / "arducopter-defaults.parm").read_text()
    assert ap.stop() == ap.returncode  # idempotent


def test_sigterm_ignored_means_sigkill(fake_binary):
    inst = free_instance(30)
    ap = ArduPilotProcess(ArduPilotOptions(fake_binary, instance=inst,
                                           extra_args=("--fake-ignore-term",)))
    ap.start()
    pid = ap.proc.pid
    t0 = time.monotonic()
    ap.stop(term_timeout_s=0.5)
    assert time.monotonic() - t0 < 5.0
    assert ap.killed and ap.returncode == -signal.SIGKILL and not _alive(pid)


def test_early_exit_is_an_error_with_its_output(fake_binary):
    ap = ArduPilotProcess(ArduPilotOptions(fake_binary, instance=free_instance(30),
                                           extra_args=("--fake-exit",)))
    with pytest.raises(SitlError, match="(?s)exited with code 3.*bad model"):
        ap.start()
    assert not ap.running


def test_port_never_opening_is_an_error_and_the_process_is_stopped(fake_binary):
    ap = ArduPilotProcess(ArduPilotOptions(fake_binary, instance=free_instance(30),
                                           extra_args=("--fake-no-port",), start_timeout_s=1.0))
    with pytest.raises(SitlError, match="did not open TCP port"):
        ap.start()
    assert ap.proc is not None and not _alive(ap.proc.pid)


def test_missing_binary_is_a_clear_error(tmp_path):
    with pytest.raises(SitlError, match="not an executable.*waf configure --board sitl"):
        ArduPilotProcess(ArduPilotOptions(tmp_path / "nope")).start()


def test_free_instance_skips_busy_ports():
    inst = free_instance(30)
    s = socket.socket()
    s.bind(("127.0.0.1", 5760 + 10 * inst))
    s.listen(1)
    try:
        assert free_instance(inst) > inst
    finally:
        s.close()


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_sitl_is_stopped_when_its_owner_is_signalled(fake_binary, sig):
    """SIGTERM: the handler stops every SITL, then the default action; SIGINT: KeyboardInterrupt
    unwinds through the context manager."""
    code = textwrap.dedent(f"""
        import signal, sys, time
        from pathlib import Path
        # a job started in the background by a non-interactive shell inherits SIGINT ignored
        signal.signal(signal.SIGINT, signal.default_int_handler)
        from drivers.sitl.process import ArduPilotOptions, ArduPilotProcess, free_instance
        with ArduPilotProcess(ArduPilotOptions(Path({str(fake_binary)!r}),
                                               instance=free_instance(30))) as ap:
            print(ap.proc.pid, flush=True)
            while True:
                time.sleep(0.05)
    """)
    owner = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True,
                             cwd=Path(__file__).resolve().parents[2])
    try:
        sitl_pid = int(owner.stdout.readline())
        assert _alive(sitl_pid)
        owner.send_signal(sig)
        owner.wait(60.0)  # generous: two busy cores (it once took over 10 s in a full suite)
        deadline = time.monotonic() + 10.0
        while _alive(sitl_pid) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not _alive(sitl_pid)
    finally:
        owner.kill()
        owner.wait()
