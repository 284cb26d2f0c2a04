"""The flight application: the one owner of time, rates and threads (issue 6 §1).

Each loop iteration: drain the link's samples into the pipeline, take the newest video frame (front-end
→ estimator), let the supervisor decide the state and the command mode, compute the target at "now"
(the estimate predicted to the command time) and send it. Operator requests from the dashboard and
the CLI come through :meth:`FlightApp.request`; the dashboard reads :meth:`FlightApp.snapshot`.

Real time: one loop thread plus one worker for blocking link commands (arming, mode changes), so the
target stream never stalls. Lockstep: :meth:`FlightApp.tick` is called by the caller's loop on the
simulated clock and link commands run inline.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from groundstation.app.fsm import COMMANDING, Fsm
from groundstation.app.pipeline import Pipeline
from groundstation.app.preflight import PreflightReport, live_checks, run_parameter_checks
from groundstation.app.recorder import FlightRecorder
from groundstation.app.requests import Request, RequestKind, RequestResult
from groundstation.app.serialize import sample_to_record
from groundstation.app.snapshot import AppSnapshot, build_snapshot
from groundstation.app.supervisor import Supervisor
from groundstation.app.supervisor_types import Action, ActionKind, CommandMode, Observations
from groundstation.config import Config
from groundstation.core.types import StatusText
from groundstation.ports import Clock, CommandResult, LinkError, VehicleLink, VideoLost, VideoSource

log = logging.getLogger(__name__)


@dataclass
class LoopStats:
    loop_ms: list[float]
    frames_processed: int = 0
    frames_skipped: int = 0
    commands_sent: int = 0


class FlightApp:
    def __init__(self, cfg: Config, link: VehicleLink, video: VideoSource, clock: Clock, *,
                 recorder: FlightRecorder | None = None, lockstep: bool = False,
                 truth_fn: Callable[[], object] | None = None) -> None:
        self.cfg = cfg
        self.link = link
        self.video = video
        self.clock = clock
        self.recorder = recorder
        self.lockstep = lockstep
        self.truth_fn = truth_fn
        t0 = clock.now()
        self.t_start_s = t0
        """ground time the application started (reports give times relative to it)"""
        self.fsm = Fsm(t0)
        self.supervisor = Supervisor(cfg, self.fsm, self._emit)
        self.pipeline = Pipeline(cfg)
        self.stats = LoopStats(loop_ms=[])
        self.preflight = PreflightReport()
        self._lock = threading.RLock()
        self._actions: queue.Queue[Action | None] = queue.Queue()
        self._results: queue.Queue[tuple[Action, CommandResult]] = queue.Queue()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._last_seq = -1
        self._last_cmd_t = -1e9
        self._last_mode = CommandMode.NONE
        self._snapshot: AppSnapshot | None = None
        self._last_health_t = -1e9
        self._n_transitions_logged = 0
        self._n_failsafes_logged = 0
        self._statustexts: list[StatusText] = []
        self.connected = False

    # --- lifecycle --------------------------------------------------------------------------------

    def connect(self, timeout_s: float = 15.0) -> None:
        """Connect the link, request the streams, read and set the parameters, start the video."""
        ident = self.link.connect(timeout_s)
        self.connected = True
        log.info("connected to %s", ident)
        self.link.request_rates(self.cfg.link.rates_hz())
        self.video.start()
        self.preflight = run_parameter_checks(self.link, ident, self.cfg)
        ht = self.preflight.hover_throttle
        self.link.set_hover_throttle(ht, self.pipeline.hover_thrust_n)
        self.pipeline.set_hover_throttle(ht)
        if self.recorder is not None:
            self.recorder.signal("start", self.clock.now(), hover_throttle=ht, identity=ident,
                                 preflight=[(c.name, c.ok, c.detail) for c in self.preflight.checks])

    def start(self) -> None:
        """Real time: start the loop and the command worker."""
        if self.lockstep:
            raise RuntimeError("lockstep runs call tick() from the simulation loop")
        for target, name in ((self._loop, "flight-loop"), (self._worker, "link-commands")):
            th = threading.Thread(target=target, name=name, daemon=True)
            th.start()
            self._threads.append(th)

    def stop(self) -> None:
        self._stop.set()
        self._actions.put(None)
        for th in self._threads:
            th.join(timeout=5.0)
        self._threads.clear()
        for closer in (self.video.stop, self.link.close):
            try:
                closer()
            except Exception:  # stopping must always finish
                log.exception("error while stopping")
        if self.recorder is not None:
            self._log_new_events(self.clock.now())
            for m in self.link.take_messages():
                self.recorder.mavlink(m.outgoing, m.t_s, m.raw)
            self.recorder.close()

    # --- operator requests ------------------------------------------------------------------------

    def request(self, req: Request) -> RequestResult:
        with self._lock:
            obs = self._observe(self.clock.now())
            res = self.supervisor.request(req, obs)
            if self.recorder is not None:
                self.recorder.signal("request", obs.t_s, request=req.kind.value, values=req.values,
                                     override=req.override, source=req.source,
                                     accepted=res.accepted, reason=res.reason)
            log.info("request %s from %s: %s (%s)", req.kind.value, req.source,
                     "accepted" if res.accepted else "refused", res.reason)
            if res.accepted and req.kind is RequestKind.ENGAGE:
                self.pipeline.capture_yaw()
            return res

    def snapshot(self) -> AppSnapshot | None:
        return self._snapshot

    # --- the loop -----------------------------------------------------------------------------

    def _loop(self) -> None:
        period = 1.0 / self.cfg.flight.command_rate_min_hz
        video_lost = False
        while not self._stop.is_set():
            try:
                frame = self.video.wait(self._last_seq, period)
                video_lost = False
            except VideoLost as exc:  # the loop goes on: the video failsafe acts on the stale video
                if not video_lost:
                    log.error("video lost: %s", exc)
                video_lost = True
                frame = None
                self._stop.wait(period)
            try:
                self.tick(frame)
            except Exception:
                log.exception("flight loop iteration failed")  # never die mid-flight
                time.sleep(0.01)

    def tick(self, frame: object | None = None) -> None:
        """One iteration; ``frame`` is the newest video frame or None."""
        t_start = time.perf_counter()
        t = self.clock.now()
        for m in self.link.take_messages():
            if self.recorder is not None:
                self.recorder.mavlink(m.outgoing, m.t_s, m.raw)
        with self._lock:
            self._drain_results(t)
            for s in self._safe_poll():
                self.pipeline.on_sample(s)
                if isinstance(s, StatusText):
                    self._statustexts.append(s)
                    del self._statustexts[:-50]
                if self.recorder is not None:
                    self.recorder.signal("sample", s.t_recv_s, sample=sample_to_record(s))
            processed = False
            if frame is not None and frame.seq > self._last_seq:  # type: ignore[attr-defined]
                if self._last_seq >= 0 and frame.seq > self._last_seq + 1:  # type: ignore[attr-defined]
                    self.stats.frames_skipped += frame.seq - self._last_seq - 1  # type: ignore[attr-defined]
                self._last_seq = frame.seq  # type: ignore[attr-defined]
                self.pipeline.on_frame(frame)  # type: ignore[arg-type]
                self.stats.frames_processed += 1
                processed = True
                if self.recorder is not None:
                    self.recorder.frame(frame.seq, frame.t_recv_s, self.pipeline.last_capture_s,  # type: ignore[attr-defined]
                                        frame.image)  # type: ignore[attr-defined]
            obs = self._observe(t)
            mode = self.supervisor.step(obs)
            cmd = None
            due = t - self._last_cmd_t >= 1.0 / self.cfg.flight.command_rate_min_hz - 1e-6
            commanded = self.fsm.state in COMMANDING and mode is not CommandMode.NONE and (
                processed or due or mode is not self._last_mode)
            if not commanded and mode is not self._last_mode:
                self.pipeline.command(t, CommandMode.NONE, self.supervisor)  # leave the old mode
            if commanded:
                cmd = self.pipeline.command(t, mode, self.supervisor)
                if cmd is not None:
                    try:
                        # the newton-to-throttle map follows the in-flight hover estimate
                        self.link.set_hover_throttle(self.pipeline.hover_throttle,
                                                     self.pipeline.hover_thrust_n)
                        self.link.send_attitude_target(cmd)
                        self.stats.commands_sent += 1
                        self._last_cmd_t = t
                    except LinkError as exc:
                        log.warning("target not sent: %s", exc)
            self._last_mode = mode
            if self.recorder is not None:
                self._record_tick(t, frame if processed else None, mode, cmd, commanded)
            self._publish(t, obs, mode)
        self.stats.loop_ms.append((time.perf_counter() - t_start) * 1e3)
        if len(self.stats.loop_ms) > 200000:
            del self.stats.loop_ms[:100000]

    def _safe_poll(self) -> list:
        try:
            return self.link.poll()
        except LinkError as exc:
            log.warning("poll: %s", exc)
            return []

    def _observe(self, t: float) -> Observations:
        p = self.pipeline
        health = self.link.health()
        vh = self.video.health()
        self.preflight = live_checks(self.preflight, health, vh, p, self.cfg, t)
        est = p.latest_estimate
        L = p.lyapunov(self.supervisor.kp, self.supervisor.v_star_mps, self.supervisor.omega_star)
        return Observations(
            t_s=t, status=self.link.status, heartbeat_age_s=health.heartbeat_age_s,
            telemetry_age_s=t - p.last_attitude_recv_s, frame_age_s=t - p.last_frame_recv_s,
            valid_flow_age_s=t - p.last_valid_flow_recv_s, height_m=p.height_above_start_m,
            clearance_m=None if est is None else est.d_m, lyapunov=L,
            preflight_ok=self.preflight.ok, distance_m=p.distance_since_engage_m)

    # --- link actions -------------------------------------------------------------------------

    def _emit(self, action: Action) -> None:
        if self.recorder is not None:
            self.recorder.signal("action", self.clock.now(), action=action.kind.value,
                                 mode=action.mode.value if action.mode else None,
                                 value=action.value, reason=action.reason)
        if self.lockstep:
            submit = getattr(self.clock, "submit", None)
            if submit is not None:  # CooperativeClock: runs between loop iterations, on sim time
                submit(lambda: self._results.put((action, self._execute(action))))
            else:
                self._results.put((action, self._execute(action)))
        else:
            self._actions.put(action)

    def _worker(self) -> None:
        while not self._stop.is_set():
            action = self._actions.get()
            if action is None:
                return
            self._results.put((action, self._execute(action)))

    def _execute(self, a: Action) -> CommandResult:
        try:
            if a.kind is ActionKind.SET_MODE and a.mode is not None:
                return self.link.commands.set_mode(a.mode)
            if a.kind is ActionKind.ARM:
                return self.link.commands.arm()
            if a.kind is ActionKind.DISARM:
                return self.link.commands.disarm(force=a.force)
            if a.kind is ActionKind.TAKEOFF:
                return self.link.commands.takeoff(a.value)
        except LinkError as exc:
            reasons = getattr(exc, "reasons", ()) or (str(exc),)
            return CommandResult(False, getattr(exc, "result", None), tuple(reasons))
        except Exception as exc:  # a driver bug must not kill the worker
            log.exception("link action %s failed", a.kind.value)
            return CommandResult(False, None, (f"{type(exc).__name__}: {exc}",))
        return CommandResult(False, None, ("unsupported action",))

    def _drain_results(self, t: float) -> None:
        while True:
            try:
                action, res = self._results.get_nowait()
            except queue.Empty:
                return
            self.supervisor.on_result(t, action, res.accepted, res.reasons)
            if self.recorder is not None:
                self.recorder.signal("action_result", t, action=action.kind.value,
                                     accepted=res.accepted, result=res.result, reasons=list(res.reasons))

    # --- logging and snapshots ----------------------------------------------------------------

    def _record_tick(self, t: float, frame: object | None, mode: CommandMode, cmd: object | None,
                     commanded: bool) -> None:
        rec = self.recorder
        assert rec is not None
        sup = self.supervisor
        rec.signal("tick", t, frame_seq=None if frame is None else frame.seq,  # type: ignore[attr-defined]
                   frame_t_recv=None if frame is None else frame.t_recv_s,  # type: ignore[attr-defined]
                   mode=mode.value, commanded=commanded, state=self.fsm.state.value,
                   kp=sup.kp, kd=sup.kd,
                   omega_star=sup.omega_star, v_star_mps=sup.v_star_mps,
                   engaged_at=sup.engaged_at_s, yaw_hold=self.pipeline.yaw_hold_rad,
                   hover_throttle=self.pipeline.hover_throttle)
        if frame is not None:
            rec.signal("flow", t, **self.pipeline.flow_record())
        est = self.pipeline.latest_estimate
        if est is not None:
            rec.signal("estimate", t, **self.pipeline.estimate_record())
        if cmd is not None:
            rec.signal("command", t, q=cmd.q_ned_frd, thrust_n=cmd.thrust_n,  # type: ignore[attr-defined]
                       saturated=list(cmd.saturated))  # type: ignore[attr-defined]
        if self.truth_fn is not None and frame is not None:
            rec.signal("truth", t, **_truth_record(self.truth_fn()))
        if t - self._last_health_t >= 1.0:
            self._last_health_t = t
            rec.signal("health", t, link=self.link.health(), video=self.video.health(),
                       loop_ms_last=self.stats.loop_ms[-1] if self.stats.loop_ms else None)
        self._log_new_events(t)

    def _log_new_events(self, t: float) -> None:
        rec = self.recorder
        if rec is None:
            return
        for tr in self.fsm.transitions[self._n_transitions_logged:]:
            rec.signal("transition", tr.t_s, old=tr.old.value, new=tr.new.value, reason=tr.reason)
        self._n_transitions_logged = len(self.fsm.transitions)
        for fs in self.supervisor.failsafes[self._n_failsafes_logged:]:
            rec.signal("failsafe", fs.t_s, kind=fs.kind.value, action=fs.action, reason=fs.reason)
        self._n_failsafes_logged = len(self.supervisor.failsafes)

    def _publish(self, t: float, obs: Observations, mode: CommandMode) -> None:
        self._snapshot = build_snapshot(self, t, obs, mode)

    @property
    def statustexts(self) -> list[StatusText]:
        return list(self._statustexts)


def _truth_record(truth: object) -> dict:
    out = {}
    for name in ("p_ned", "v_ned", "q_ned_frd", "clearance_m", "normal_ned", "w_ned", "collided"):
        v = getattr(truth, name, None)
        if v is not None:
            out[name] = np.asarray(v).tolist() if not isinstance(v, bool | float) else v
    return out
