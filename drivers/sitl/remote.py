"""The parent's handle on the physics process (:mod:`drivers.sitl.serve`).

    with BridgeProcess(BridgeProcessOptions("paper-experiment", overrides, udp_port=9002)) as b:
        b.mjpeg_url, b.latest_truth(), b.truth_history, b.status, b.collision

Starts ``python -m drivers.sitl.serve`` with a pipe on its stdin (closed = the child stops, so it
never outlives us) and reads its stdout lines in a thread. Truth samples keep their ``t_mono_s``
stamp, which is this machine's monotonic clock, the ground station's clock in real-time runs.
"""

from __future__ import annotations

import json
import logging
import os
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from drivers.sim.world import TruthState
from drivers.sitl.process import SitlError
from drivers.sitl.serve import truth_from_dict

log = logging.getLogger(__name__)

_REPO = Path(__file__).resolve().parents[2]


@dataclass(frozen=True)
class BridgeProcessOptions:
    scenario: str
    overrides: Sequence[str] = ()
    udp_port: int = 9002
    parm: Path | None = None
    rangefinder: bool = False
    video: bool = True
    frame_rate_hz: float = 1200.0
    log_dir: Path | None = None
    """the child's stderr goes to ``bridge.log`` there (else it is discarded after a tail)"""
    start_timeout_s: float = 60.0
    history_max: int = 200000
    extra_args: tuple[str, ...] = field(default=())


@dataclass(frozen=True, slots=True)
class TimedTruth:
    t_mono_s: float
    truth: TruthState


class BridgeProcess:
    def __init__(self, options: BridgeProcessOptions) -> None:
        self.options = options
        self.proc: subprocess.Popen[str] | None = None
        self.ready: dict[str, Any] | None = None
        self.status: dict[str, Any] = {}
        self.errors: list[str] = []
        self.truth_history: list[TimedTruth] = []
        self.collision: TimedTruth | None = None
        self.returncode: int | None = None
        self._lock = threading.Lock()
        self._ready = threading.Event()
        self._reader: threading.Thread | None = None
        self._stderr_path: Path | None = None
        self._stderr_file: Any = None

    # --- lifecycle ------------------------------------------------------------------------------

    def command(self) -> list[str]:
        o = self.options
        cmd = [sys.executable, "-m", "drivers.sitl.serve", "--scenario", o.scenario,
               "--udp-port", str(o.udp_port), "--frame-rate", f"{o.frame_rate_hz:g}"]
        for s in o.overrides:
            cmd += ["--set", s]
        if o.parm is not None:
            cmd += ["--parm", str(o.parm)]
        if o.rangefinder:
            cmd.append("--rangefinder")
        if not o.video:
            cmd.append("--no-video")
        return cmd + list(o.extra_args)

    def start(self) -> None:
        o = self.options
        env = dict(os.environ)
        extra = env.get("PYTHONPATH")
        env["PYTHONPATH"] = str(_REPO) + (os.pathsep + extra if extra else "")
        if o.log_dir is not None:
            Path(o.log_dir).mkdir(parents=True, exist_ok=True)
            self._stderr_path = Path(o.log_dir) / "bridge.log"
            self._stderr_file = open(self._stderr_path, "w")  # noqa: SIM115 - closed in stop()
            stderr: Any = self._stderr_file
        else:
            stderr = subprocess.PIPE
        cmd = self.command()
        log.info("starting the physics process: %s", " ".join(cmd))
        self.proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=stderr, text=True, bufsize=1, env=env, cwd=_REPO)
        self._reader = threading.Thread(target=self._read, name="sitl-bridge-reader", daemon=True)
        self._reader.start()
        if stderr is subprocess.PIPE:
            threading.Thread(target=self._drain_stderr, name="sitl-bridge-stderr",
                             daemon=True).start()
        deadline = time.monotonic() + o.start_timeout_s
        while not self._ready.wait(0.1):
            if self.proc.poll() is not None or time.monotonic() > deadline:
                self.stop()
                tail = "; ".join(self.errors[-5:])
                if not tail and self._stderr_path is not None and self._stderr_path.exists():
                    tail = self._stderr_path.read_text()[-1500:]
                raise SitlError(f"the physics process did not start (exit code {self.returncode}): "
                                f"{tail or 'no output'}")

    def stop(self, timeout_s: float = 10.0) -> int | None:
        proc = self.proc
        if proc is not None and proc.poll() is None:
            try:
                assert proc.stdin is not None
                proc.stdin.close()  # the child stops on EOF
            except OSError:
                pass
            try:
                proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                proc.terminate()
                try:
                    proc.wait(3.0)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait(3.0)
        if proc is not None:
            self.returncode = proc.poll()
        if self._reader is not None:
            self._reader.join(timeout=5.0)
        if self._stderr_file is not None:
            self._stderr_file.close()
            self._stderr_file = None
        return self.returncode

    def __enter__(self) -> BridgeProcess:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def running(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    # --- what the child reports -----------------------------------------------------------------

    @property
    def mjpeg_url(self) -> str | None:
        return None if self.ready is None else self.ready.get("mjpeg_url")

    @property
    def hover_throttle(self) -> float | None:
        return None if self.ready is None else self.ready.get("hover_throttle")

    def latest_truth(self) -> TruthState | None:
        with self._lock:
            return self.truth_history[-1].truth if self.truth_history else None

    def history(self) -> list[TimedTruth]:
        with self._lock:
            return list(self.truth_history)

    def _read(self) -> None:
        proc = self.proc
        assert proc is not None and proc.stdout is not None
        for line in proc.stdout:
            kind, _, payload = line.strip().partition(" ")
            try:
                data = json.loads(payload) if payload else {}
            except json.JSONDecodeError:
                log.debug("physics process: %s", line.rstrip())
                continue
            if kind == "TRUTH":
                t = data.pop("t_mono_s", time.monotonic())
                tt = TimedTruth(float(t), truth_from_dict(data))
                with self._lock:
                    self.truth_history.append(tt)
                    if len(self.truth_history) > self.options.history_max:
                        del self.truth_history[: self.options.history_max // 2]
                    if tt.truth.collided and self.collision is None:
                        self.collision = tt
            elif kind == "STATUS":
                self.status = data
            elif kind == "READY":
                self.ready = data
                self._ready.set()
            elif kind == "ERROR":
                self.errors.append(str(data.get("message")))
                log.error("physics process: %s", data.get("message"))

    def _drain_stderr(self) -> None:
        proc = self.proc
        assert proc is not None and proc.stderr is not None
        for line in proc.stderr:
            line = line.rstrip()
            if line:
                self.errors.append(line)
                del self.errors[:-50]
                log.debug("physics process: %s", line)
