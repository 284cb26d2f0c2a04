"""A simulator in its own process, reporting on its stdout (the built-in world and the SITL bridge).

A separate process keeps the physics (hundreds of ticks per second, the camera renders, the
autopilot emulator) off the ground station's interpreter lock, so the two use both cores and the
ground station sees its vehicle exactly as it would see a real one: over sockets.

The child writes one line per message, ``KIND {json}``:

- ``READY {...}`` once its endpoints are bound (ports, URLs, the true hover throttle, ...);
- ``TRUTH {...}`` at each camera capture: the world's TruthState (arrays as lists) plus ``t_mono_s``,
  the time of that tick on the monotonic clock (CLOCK_MONOTONIC, the same in every process of the
  machine: the ground station's clock in real-time runs);
- ``STATUS {...}`` now and then, and at the end;
- ``ERROR {"message"}`` when the simulation died.

It stops on SIGTERM / SIGINT or when its stdin closes, so it never outlives its parent; it runs in
its own session, so a Ctrl-C at the terminal goes to the parent alone. The parent may write
commands to its stdin, one ``KIND {json}`` line each (:meth:`ChildProcess.send`); the simulator
serves ``FAULT {"kind": "video" | "telemetry" | "silent", "duration_s"}`` (a fault from now) and
answers ``FAULTED {"kind", "t_s", "t_mono_s"}`` (its start in world and monotonic time).
"""

from __future__ import annotations

import json
import logging
import math
import os
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from drivers.sim.world import TruthState

log = logging.getLogger(__name__)

_REPO = Path(__file__).resolve().parents[2]
_TRUTH_FIELDS = tuple(f.name for f in fields(TruthState))


def truth_to_dict(truth: TruthState) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for name in _TRUTH_FIELDS:
        v = getattr(truth, name)
        if isinstance(v, np.ndarray):
            out[name] = v.tolist()
        elif isinstance(v, bool | np.bool_):
            out[name] = bool(v)
        else:
            x = float(v)
            out[name] = x if math.isfinite(x) else None
    return out


def truth_from_dict(d: dict[str, Any]) -> TruthState:
    kw: dict[str, Any] = {}
    for name in _TRUTH_FIELDS:
        if name not in d:
            continue
        v = d[name]
        kw[name] = np.array(v, dtype=float) if isinstance(v, list) else (math.nan if v is None else v)
    return TruthState(**kw)


class LineOut:
    """The child's side: line-buffered, thread-safe writer of ``KIND {json}`` lines."""

    def __init__(self, stream: Any) -> None:
        self._stream = stream
        self._lock = threading.Lock()
        self.broken = False

    def send(self, kind: str, payload: dict[str, Any]) -> None:
        line = f"{kind} {json.dumps(payload, separators=(',', ':'))}\n"
        with self._lock:
            if self.broken:
                return
            try:
                self._stream.write(line)
                self._stream.flush()
            except (BrokenPipeError, OSError, ValueError):
                self.broken = True


def stop_on_stdin_eof(stop: threading.Event,
                      on_command: Callable[[str, dict[str, Any]], None] | None = None) -> None:
    """The child's side: set ``stop`` when the parent closes our stdin (or dies); hand each
    ``KIND {json}`` line to ``on_command`` (lines that do not parse are logged and skipped)."""

    def watch() -> None:
        try:
            for line in sys.stdin:
                kind, _, payload = line.strip().partition(" ")
                if on_command is None or not kind:
                    continue
                try:
                    data = json.loads(payload) if payload else {}
                    on_command(kind, data if isinstance(data, dict) else {})
                except (ValueError, TypeError, KeyError) as exc:
                    log.warning("command %r refused: %s", line.strip()[:200], exc)
        except (OSError, ValueError):
            pass
        stop.set()

    threading.Thread(target=watch, name="stdin-watch", daemon=True).start()


@dataclass(frozen=True, slots=True)
class TimedTruth:
    t_mono_s: float
    truth: TruthState


class ChildProcess:
    """The parent's handle: starts ``python -m MODULE ARGS``, reads its lines in a thread."""

    def __init__(self, module: str, args: Sequence[str], *, name: str = "simulator",
                 log_dir: Path | None = None, log_name: str = "simulator.log",
                 start_timeout_s: float = 60.0, history_max: int = 200000,
                 error_cls: type[Exception] = RuntimeError) -> None:
        self.module = module
        self.args = list(args)
        self.name = name
        self.log_dir = log_dir
        self.log_name = log_name
        self.start_timeout_s = start_timeout_s
        self.history_max = history_max
        self.error_cls = error_cls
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
        self.replies: list[tuple[str, dict[str, Any]]] = []
        """lines other than TRUTH/STATUS/READY/ERROR (answers to :meth:`send`), in order"""
        self._replied = threading.Condition(self._lock)

    def command(self) -> list[str]:
        return [sys.executable, "-m", self.module, *self.args]

    def start(self) -> None:
        env = dict(os.environ)
        extra = env.get("PYTHONPATH")
        env["PYTHONPATH"] = str(_REPO) + (os.pathsep + extra if extra else "")
        if self.log_dir is not None:
            Path(self.log_dir).mkdir(parents=True, exist_ok=True)
            self._stderr_path = Path(self.log_dir) / self.log_name
            self._stderr_file = open(self._stderr_path, "w")  # noqa: SIM115 - closed in stop()
            stderr: Any = self._stderr_file
        else:
            stderr = subprocess.PIPE
        cmd = self.command()
        log.info("starting the %s process: %s", self.name, " ".join(cmd))
        # its own session: a Ctrl-C at the terminal reaches only the ground station, which then
        # stops in order (video, link, this process) instead of losing its vehicle first
        self.proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=stderr, text=True, bufsize=1, env=env, cwd=_REPO,
                                     start_new_session=True)
        self._reader = threading.Thread(target=self._read, name=f"{self.name}-reader", daemon=True)
        self._reader.start()
        if stderr is subprocess.PIPE:
            threading.Thread(target=self._drain_stderr, name=f"{self.name}-stderr", daemon=True).start()
        deadline = time.monotonic() + self.start_timeout_s
        while not self._ready.wait(0.1):
            if self.proc.poll() is not None or time.monotonic() > deadline:
                self.stop()
                tail = "; ".join(self.errors[-5:])
                if not tail and self._stderr_path is not None and self._stderr_path.exists():
                    tail = self._stderr_path.read_text()[-1500:]
                raise self.error_cls(f"the {self.name} process did not start (exit code "
                                     f"{self.returncode}): {tail or 'no output'}")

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

    def send(self, kind: str, payload: dict[str, Any]) -> None:
        """One command line to the child's stdin."""
        proc = self.proc
        if proc is None or proc.stdin is None or proc.poll() is not None:
            raise self.error_cls(f"the {self.name} process is not running")
        with self._lock:
            proc.stdin.write(f"{kind} {json.dumps(payload)}\n")
            proc.stdin.flush()

    def wait_reply(self, kind: str, n_before: int, timeout_s: float = 5.0) -> dict[str, Any]:
        """The first ``kind`` reply after the first ``n_before`` replies."""
        deadline = time.monotonic() + timeout_s
        with self._replied:
            while True:
                for k, data in self.replies[n_before:]:
                    if k == kind:
                        return data
                left = deadline - time.monotonic()
                if left <= 0:
                    raise self.error_cls(f"the {self.name} process did not answer {kind}")
                self._replied.wait(left)

    def __enter__(self) -> ChildProcess:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def running(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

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
                log.debug("%s process: %s", self.name, line.rstrip())
                continue
            if kind == "TRUTH":
                t = data.pop("t_mono_s", time.monotonic())
                tt = TimedTruth(float(t), truth_from_dict(data))
                with self._lock:
                    self.truth_history.append(tt)
                    if len(self.truth_history) > self.history_max:
                        del self.truth_history[: self.history_max // 2]
                    if tt.truth.collided and self.collision is None:
                        self.collision = tt
            elif kind == "STATUS":
                self.status = data
            elif kind == "READY":
                self.ready = data
                self._ready.set()
            elif kind == "ERROR":
                self.errors.append(str(data.get("message")))
                log.error("%s process: %s", self.name, data.get("message"))
            elif kind:
                with self._replied:
                    self.replies.append((kind, data))
                    self._replied.notify_all()

    def _drain_stderr(self) -> None:
        proc = self.proc
        assert proc is not None and proc.stderr is not None
        for line in proc.stderr:
            line = line.rstrip()
            if line:
                self.errors.append(line)
                del self.errors[:-50]
                log.debug("%s process: %s", self.name, line)
