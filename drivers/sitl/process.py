"""Launching ArduPilot SITL (``arducopter --model JSON``) and ALWAYS stopping it.

    with ArduPilotProcess(ArduPilotOptions(binary, defaults=PARM)) as ap:   # temp dir, launch,
        ap.mavlink_url            # "tcp:127.0.0.1:5760"                       # wait for TCP 5760
        ...
    # stopped: SIGTERM, then SIGKILL (a JSON-mode SITL whose physics is gone ignores SIGTERM)

The process runs in its own temporary directory (it writes ``eeprom.bin``, ``logs/``, ...), which is
removed afterwards; its output goes to ``arducopter.log`` in ``log_dir`` when given (kept, with its
dataflash logs), else in the temporary directory. It gets its own process group so that stopping it
also stops anything it started. Stopping is guaranteed three ways: the context manager, an
``atexit`` hook, and SIGTERM / SIGHUP handlers installed while any SITL runs (they stop every live
SITL, then re-raise the signal's default behaviour, or call the previous handler). Ctrl-C raises
KeyboardInterrupt, which unwinds through the context manager.

Instance ``N`` (``-I N``) shifts every port by 10 N: MAVLink TCP 5760 + 10 N, JSON UDP 9002 + 10 N.
:func:`free_instance` finds an instance whose ports are free (other SITLs may run on this machine).
"""

from __future__ import annotations

import atexit
import logging
import os
import shutil
import signal
import socket
import subprocess
import tempfile
import threading
import time
import weakref
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import Any

log = logging.getLogger(__name__)

MAVLINK_TCP_PORT = 5760
JSON_UDP_PORT = 9002
#: configs/ardupilot/x4-flyer.parm
DEFAULT_PARM = Path(__file__).resolve().parents[2] / "configs" / "ardupilot" / "x4-flyer.parm"


class SitlError(RuntimeError):
    """ArduPilot SITL could not be started (missing binary, exited early, port never opened)."""


@dataclass(frozen=True)
class ArduPilotOptions:
    binary: Path
    defaults: Path = DEFAULT_PARM
    extra_params: dict[str, float] = field(default_factory=dict)
    """appended to the defaults file (later lines win): scenario values, --ap-param"""
    instance: int = 0
    physics_host: str = "127.0.0.1"
    speedup: float = 1.0
    home: str | None = None
    """"lat,lon,alt,yaw"; None = SITL's default (CMAC, 584 m)"""
    log_dir: Path | None = None
    start_timeout_s: float = 60.0
    wipe: bool = True
    """-w: start from the defaults, not from a previous eeprom (the directory is fresh anyway)"""
    extra_args: tuple[str, ...] = ()


def port_free(port: int, kind: int = socket.SOCK_STREAM, host: str = "127.0.0.1") -> bool:
    """Whether a server could bind the port now (TCP with SO_REUSEADDR, as SITL binds: a
    connection lingering in TIME_WAIT does not count, a listening socket does)."""
    s = socket.socket(socket.AF_INET, kind)
    if kind == socket.SOCK_STREAM:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        s.bind((host, port))
        return True
    except OSError:
        return False
    finally:
        s.close()


def free_instance(start: int = 0, stop: int = 50) -> int:
    """The first SITL instance whose MAVLink TCP ports (5760-5763 + 10 N) and JSON UDP port
    are free."""
    for n in range(start, stop):
        base = MAVLINK_TCP_PORT + 10 * n
        if all(port_free(base + k) for k in range(4)) and port_free(JSON_UDP_PORT + 10 * n,
                                                                      socket.SOCK_DGRAM):
            return n
    raise SitlError(f"no free SITL instance in {start}..{stop - 1}")


def write_defaults(base: Path, extra: dict[str, float], out: Path) -> Path:
    """``base`` plus one line per extra parameter (ArduPilot applies later lines last)."""
    text = base.read_text()
    if not text.endswith("\n"):
        text += "\n"
    if extra:
        text += "# --- added for this run (scenario / command line) ---\n"
        text += "".join(f"{name} {value:g}\n" for name, value in extra.items())
    out.write_text(text)
    return out


# --- stopping every SITL, whatever happens ------------------------------------------------------

_LIVE: weakref.WeakSet[ArduPilotProcess] = weakref.WeakSet()
_LIVE_LOCK = threading.Lock()
_PREVIOUS: dict[int, Any] = {}
_HANDLED = (signal.SIGTERM, signal.SIGHUP)


def _stop_all() -> None:
    with _LIVE_LOCK:
        procs = list(_LIVE)
    for p in procs:
        try:
            p.stop()
        except Exception:  # atexit / signal path: stop the others anyway
            log.exception("stopping SITL failed")


def _on_signal(signum: int, frame: FrameType | None) -> None:
    _stop_all()
    prev = _PREVIOUS.get(signum)
    if callable(prev):
        prev(signum, frame)
        return
    signal.signal(signum, signal.SIG_DFL)
    os.kill(os.getpid(), signum)


def _install_handlers() -> None:
    if threading.current_thread() is not threading.main_thread():
        return
    for sig in _HANDLED:
        if sig in _PREVIOUS:
            continue
        prev = signal.getsignal(sig)
        if prev is _on_signal:
            continue
        _PREVIOUS[sig] = prev
        signal.signal(sig, _on_signal)


def _restore_handlers() -> None:
    if threading.current_thread() is not threading.main_thread():
        return
    for sig, prev in list(_PREVIOUS.items()):
        if signal.getsignal(sig) is _on_signal:
            signal.signal(sig, prev if prev is not None else signal.SIG_DFL)
        del _PREVIOUS[sig]


atexit.register(_stop_all)


class ArduPilotProcess:
    """One running ``arducopter``; see the module docstring."""

    def __init__(self, options: ArduPilotOptions) -> None:
        self.options = options
        self.proc: subprocess.Popen[bytes] | None = None
        self.workdir: Path | None = None
        self.log_path: Path | None = None
        self._log_file: Any = None
        self._tmp: tempfile.TemporaryDirectory[str] | None = None
        self.returncode: int | None = None
        self.started_at: float | None = None
        self.killed = False

    @property
    def mavlink_port(self) -> int:
        return MAVLINK_TCP_PORT + 10 * self.options.instance

    @property
    def json_port(self) -> int:
        return JSON_UDP_PORT + 10 * self.options.instance

    @property
    def mavlink_url(self) -> str:
        return f"tcp:127.0.0.1:{self.mavlink_port}"

    @property
    def running(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def command(self, defaults: Path) -> list[str]:
        o = self.options
        cmd = [str(o.binary), "--model", f"JSON:{o.physics_host}", "--speedup", f"{o.speedup:g}",
               f"-I{o.instance}", "--defaults", str(defaults)]
        if o.wipe:
            cmd.append("-w")
        if o.home:
            cmd += ["--home", o.home]
        return cmd + list(o.extra_args)

    def start(self) -> None:
        o = self.options
        binary = Path(o.binary)
        if not binary.is_file() or not os.access(binary, os.X_OK):
            raise SitlError(f"{binary}: not an executable file (build ArduPilot's SITL copter "
                            "target: ./waf configure --board sitl && ./waf copter)")
        if not Path(o.defaults).is_file():
            raise SitlError(f"{o.defaults}: no such parameter file")
        self._tmp = tempfile.TemporaryDirectory(prefix="gs-sitl-")
        self.workdir = Path(self._tmp.name)
        defaults = write_defaults(Path(o.defaults), o.extra_params, self.workdir / "defaults.parm")
        log_dir = Path(o.log_dir) if o.log_dir else self.workdir
        log_dir.mkdir(parents=True, exist_ok=True)
        self.log_path = log_dir / "arducopter.log"
        if o.log_dir:
            shutil.copy(defaults, log_dir / "arducopter-defaults.parm")
        self._log_file = open(self.log_path, "wb")  # noqa: SIM115 - closed in stop()
        cmd = self.command(defaults)
        log.info("starting %s (in %s)", " ".join(cmd), self.workdir)
        with _LIVE_LOCK:
            _LIVE.add(self)
        _install_handlers()
        self.proc = subprocess.Popen(cmd, cwd=self.workdir, stdin=subprocess.DEVNULL,
                                     stdout=self._log_file, stderr=subprocess.STDOUT,
                                     start_new_session=True)
        self.started_at = time.monotonic()
        try:
            self._wait_port(o.start_timeout_s)
        except BaseException:
            self.stop()
            raise

    def _wait_port(self, timeout_s: float) -> None:
        """Until SITL listens on its MAVLink port (checked without connecting: SITL would take the
        first connection as its ground station)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.proc is None or self.proc.poll() is not None:
                code = self.proc.returncode if self.proc else "?"
                raise SitlError(f"arducopter exited with code {code} during start-up; "
                                f"output: {self.output_tail()}")
            if _listening(self.mavlink_port):
                log.info("SITL listening on tcp:127.0.0.1:%d after %.1f s", self.mavlink_port,
                         time.monotonic() - (self.started_at or 0.0))
                return
            time.sleep(0.05)
        raise SitlError(f"arducopter did not open TCP port {self.mavlink_port} within "
                        f"{timeout_s:.0f} s; output: {self.output_tail()}")

    def output_tail(self, n: int = 2000) -> str:
        if self.log_path is None or not self.log_path.exists():
            return ""
        data = self.log_path.read_bytes()[-n:]
        return data.decode("utf-8", "replace")

    def stop(self, term_timeout_s: float = 2.0) -> int | None:
        """SIGTERM, then SIGKILL after ``term_timeout_s``; idempotent."""
        proc = self.proc
        if proc is not None and proc.poll() is None:
            for sig, wait in ((signal.SIGTERM, term_timeout_s), (signal.SIGKILL, 5.0)):
                try:
                    os.killpg(proc.pid, sig)
                except ProcessLookupError:
                    break
                except PermissionError:  # not our group (should not happen): the process alone
                    proc.send_signal(sig)
                try:
                    proc.wait(wait)
                    break
                except subprocess.TimeoutExpired:
                    if sig is signal.SIGKILL:
                        log.error("arducopter (pid %d) survived SIGKILL", proc.pid)
                    else:
                        self.killed = True
                        log.info("arducopter ignored SIGTERM (JSON mode without physics): SIGKILL")
        if proc is not None:
            self.returncode = proc.poll()
        if self._log_file is not None:
            self._log_file.close()
            self._log_file = None
        with _LIVE_LOCK:
            _LIVE.discard(self)
            last = not _LIVE
        if last:
            _restore_handlers()
        self._keep_logs()
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None
        return self.returncode

    def _keep_logs(self) -> None:
        """Copy ArduPilot's dataflash logs (``logs/*.BIN``) to ``log_dir`` before the temporary
        directory goes."""
        o = self.options
        if o.log_dir is None or self.workdir is None:
            return
        for f in sorted((self.workdir / "logs").glob("*.BIN")):
            try:
                shutil.copy(f, Path(o.log_dir) / f"arducopter-{f.name}")
            except OSError as exc:
                log.warning("could not keep %s: %s", f, exc)

    def __enter__(self) -> ArduPilotProcess:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def _listening(port: int) -> bool:
    """Whether some process listens on 127.0.0.1:port or 0.0.0.0:port (TCP), from /proc/net/tcp;
    falls back to a bind test where /proc is not available."""
    try:
        text = Path("/proc/net/tcp").read_text()
    except OSError:
        return not port_free(port)
    hexport = f"{port:04X}"
    for line in text.splitlines()[1:]:
        parts = line.split()
        if len(parts) > 3 and parts[3] == "0A" and parts[1].endswith(":" + hexport):
            return True
    return False
