"""Launching PX4 SITL in simulation-in-hardware mode (SIH: the quadrotor's physics inside PX4, no
Gazebo) and ALWAYS stopping it.

    with Px4Sitl(Px4SitlOptions(Path("/work/px4-src/build/px4_sitl_default"))) as px4:
        px4.offboard_url   # "udpin://0.0.0.0:14540" (+ N): where PX4 sends its offboard/API link
        px4.gcs_url        # "udpout:127.0.0.1:18570" (+ N): PX4's GCS link, for an observer
    # stopped: SIGTERM to its process group, then SIGKILL

What runs is what ``make px4_sitl sihsim_quadx`` runs minus the interactive shell:
``BUILD/bin/px4 -d -i N -w WORKDIR BUILD/etc`` with ``PX4_SIM_MODEL=sihsim_quadx`` and
``PX4_SIMULATOR=sihsim``, in a fresh temporary working directory (parameters, the ``.ulg`` flight
logs of about 35 MB a run), removed afterwards unless ``log_dir`` is given (then PX4's output goes
to ``log_dir/px4.log``).

Instance ``N`` (``-i N``, ROMFS ``init.d-posix/px4-rc.mavlink``): MAV_SYS_ID = N + 1, the offboard
link listens on 14580 + N and sends to 14540 + N, the GCS link listens on 18570 + N and sends to
14550 (every instance). PX4 answers the first local address that speaks to a link (``partner IP``):
an observer that sends a HEARTBEAT to 18570 + N gets the GCS link's stream from then on, whatever
listens on 14550. :func:`free_instance` takes an instance whose ports are free and holds a lock file
for it while PX4 runs (two test runs on one machine never share an instance).

Lockstep: PX4's SIH lockstep (``ENABLE_LOCKSTEP_SCHEDULER``, on in ``px4_sitl_default``) is internal:
SIH sets PX4's clock itself (``sih.cpp`` ``lockstep_loop``: ``px4_clock_settime`` every 4 ms of
simulated time) and sleeps the wall-clock rest of the step (``PX4_SIM_SPEED_FACTOR``). Nothing
outside PX4 can hold its clock: a ground station can only run beside it in real time. Starved of
CPU, that clock slows down (1-29 % measured here: benchmarks/bench_px4_clock.py); a
``px4_sitl_nolockstep`` build (SIH on the wall clock) has no drift. Either build directory works.
"""

from __future__ import annotations

import atexit
import fcntl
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
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

log = logging.getLogger(__name__)

OFFBOARD_REMOTE_PORT = 14540
OFFBOARD_LOCAL_PORT = 14580
GCS_LOCAL_PORT = 18570
#: the other UDP ports an instance binds (payload, gimbal, SIH display: px4-rc.mavlink)
OTHER_LOCAL_PORTS = (14280, 13030, 19450)
READY_LINE = "Startup script returned successfully"
LOCK_DIR = Path(tempfile.gettempdir())


class Px4SitlError(RuntimeError):
    """PX4 SITL could not be started (no build, exited early, never finished its start-up)."""


@dataclass(frozen=True)
class Px4SitlOptions:
    build_dir: Path
    """a PX4 SITL build directory (``build/px4_sitl_default``: ``bin/px4`` and ``etc/``)"""
    instance: int | None = None
    """None: the first free one (:func:`free_instance`)"""
    model: str = "sihsim_quadx"
    speed_factor: float = 1.0
    """PX4_SIM_SPEED_FACTOR (SIH's wall-clock pacing)"""
    log_dir: Path | None = None
    start_timeout_s: float = 60.0


def check_build(build_dir: Path) -> str | None:
    """Why ``build_dir`` is not a usable PX4 SITL build, None when it is."""
    if not (build_dir / "bin" / "px4").is_file() or not os.access(build_dir / "bin" / "px4", os.X_OK):
        return f"{build_dir}/bin/px4 is not an executable file"
    if not (build_dir / "etc" / "init.d-posix" / "rcS").is_file():
        return f"{build_dir}/etc/init.d-posix/rcS is missing (not a px4_sitl build directory)"
    return None


def _udp_free(port: int) -> bool:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.bind(("0.0.0.0", port))
        return True
    except OSError:
        return False
    finally:
        s.close()


def instance_ports(n: int) -> tuple[int, ...]:
    """The UDP ports instance ``n`` binds."""
    return (OFFBOARD_LOCAL_PORT + n, GCS_LOCAL_PORT + n, *(p + n for p in OTHER_LOCAL_PORTS))


def free_instance(start: int = 0, stop: int = 10) -> tuple[int, IO[str]]:
    """The first instance (0..9: from 10 on PX4 shares its offboard port) with free ports and no
    other holder, and its lock file (open, locked: close it to release the instance)."""
    for n in range(start, stop):
        f = open(LOCK_DIR / f"groundstation-px4-sitl-{n}.lock", "w")  # noqa: SIM115 - held open
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.close()
            continue
        if all(_udp_free(p) for p in instance_ports(n)) and _udp_free(OFFBOARD_REMOTE_PORT + n):
            return n, f
        f.close()
    raise Px4SitlError(f"no free PX4 SITL instance in {start}..{stop - 1}")


_LIVE: weakref.WeakSet[Px4Sitl] = weakref.WeakSet()
_LIVE_LOCK = threading.Lock()


def _stop_all() -> None:
    with _LIVE_LOCK:
        procs = list(_LIVE)
    for p in procs:
        try:
            p.stop()
        except Exception:  # atexit: stop the others anyway
            log.exception("stopping PX4 SITL failed")


atexit.register(_stop_all)


class Px4Sitl:
    """One running PX4 SIH; see the module docstring."""

    def __init__(self, options: Px4SitlOptions) -> None:
        self.options = options
        self.instance: int | None = options.instance
        self.proc: subprocess.Popen[bytes] | None = None
        self.workdir: Path | None = None
        self.log_path: Path | None = None
        self.started_at: float | None = None
        """monotonic time PX4 was launched"""
        self.returncode: int | None = None
        self._lock: IO[str] | None = None
        self._log: IO[bytes] | None = None
        self._tmp: tempfile.TemporaryDirectory[str] | None = None

    def _n(self) -> int:
        if self.instance is None:
            raise Px4SitlError("not started")
        return self.instance

    @property
    def system_id(self) -> int:
        return self._n() + 1

    @property
    def offboard_port(self) -> int:
        """where PX4's offboard/API link sends (MAVSDK's ``udpin://0.0.0.0:PORT``)"""
        return OFFBOARD_REMOTE_PORT + self._n()

    @property
    def offboard_url(self) -> str:
        return f"udpin://0.0.0.0:{self.offboard_port}"

    @property
    def gcs_url(self) -> str:
        """PX4's GCS link, to be spoken to first (pymavlink syntax)"""
        return f"udpout:127.0.0.1:{GCS_LOCAL_PORT + self._n()}"

    @property
    def sih_url(self) -> str:
        """SIH's display link (HIL_STATE_QUATERNION: SIH's true state), to be spoken to first"""
        return f"udpout:127.0.0.1:{OTHER_LOCAL_PORTS[2] + self._n()}"

    @property
    def running(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def command(self, workdir: Path) -> list[str]:
        b = self.options.build_dir.resolve()
        return [str(b / "bin" / "px4"), "-d", "-i", str(self._n()), "-w", str(workdir),
                str(b / "etc")]

    def start(self) -> Px4Sitl:
        o = self.options
        why = check_build(o.build_dir)
        if why is not None:
            raise Px4SitlError(why)
        if self.instance is None:
            self.instance, self._lock = free_instance()
        self._tmp = tempfile.TemporaryDirectory(prefix=f"px4-sitl-{self.instance}-")
        self.workdir = Path(self._tmp.name)
        out_dir = o.log_dir if o.log_dir is not None else self.workdir
        out_dir.mkdir(parents=True, exist_ok=True)
        self.log_path = out_dir / "px4.log"
        self._log = open(self.log_path, "wb")  # noqa: SIM115 - closed in stop()
        env = dict(os.environ, PX4_SIM_MODEL=o.model, PX4_SIMULATOR="sihsim",
                   PX4_SIM_SPEED_FACTOR=f"{o.speed_factor:g}")
        with _LIVE_LOCK:
            _LIVE.add(self)
        self.started_at = time.monotonic()
        self.proc = subprocess.Popen(self.command(self.workdir), cwd=self.workdir, env=env,
                                     stdin=subprocess.DEVNULL, stdout=self._log,
                                     stderr=subprocess.STDOUT, start_new_session=True)
        log.info("PX4 SITL instance %d started (pid %d) in %s", self.instance, self.proc.pid,
                 self.workdir)
        try:
            self._wait_ready()
        except BaseException:
            self.stop()
            raise
        return self

    def output(self) -> str:
        if self.log_path is None or not self.log_path.exists():
            return ""
        return self.log_path.read_text(errors="replace")

    def _wait_ready(self) -> None:
        end = time.monotonic() + self.options.start_timeout_s
        while time.monotonic() < end:
            if self.proc is not None and self.proc.poll() is not None:
                raise Px4SitlError(f"PX4 exited with {self.proc.returncode} during start-up: "
                                   f"{self.output()[-600:]}")
            if READY_LINE in self.output():
                return
            time.sleep(0.1)
        raise Px4SitlError(f"PX4 did not finish its start-up within "
                           f"{self.options.start_timeout_s:g} s: {self.output()[-600:]}")

    def stop(self) -> None:
        """SIGTERM to the process group, SIGKILL after 5 s; lock and temporary files released.
        Idempotent."""
        proc, self.proc = self.proc, None
        if proc is not None:
            if proc.poll() is None:
                _signal_group(proc, signal.SIGTERM)
                try:
                    proc.wait(timeout=5.0)
                except subprocess.TimeoutExpired:
                    _signal_group(proc, signal.SIGKILL)
                    proc.wait(timeout=5.0)
            self.returncode = proc.returncode
        if self._log is not None:
            self._log.close()
            self._log = None
        if self.options.log_dir is None and self._tmp is not None:
            shutil.rmtree(self._tmp.name, ignore_errors=True)
        if self._tmp is not None:
            self._tmp = None
        if self._lock is not None:
            self._lock.close()
            self._lock = None
        with _LIVE_LOCK:
            _LIVE.discard(self)

    def __enter__(self) -> Px4Sitl:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def _signal_group(proc: subprocess.Popen[Any], sig: int) -> None:
    try:
        os.killpg(proc.pid, sig)
    except ProcessLookupError:
        pass
