"""The vision chain of the flight: attitude history, latency, flow front-end and terrain estimator.

Wires the pure core parts with the configuration: frames are stamped at capture time (arrival −
video latency, the configured value or the online estimate when confident), the front-end measures
the flow between consecutive frames, and usable measurements go into the estimator at their capture
time (it re-propagates to now).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from groundstation.config import Config
from groundstation.config.vision import latency_params
from groundstation.core.estimator import TerrainEstimate, TerrainEstimator
from groundstation.core.frameclock import FrameClock
from groundstation.core.frontend import FlowFrontEnd
from groundstation.core.latency import (
    LatencyEstimate,
    LatencyEstimator,
    LatencyStatus,
    choose_latency,
)
from groundstation.core.types import AttitudeSample, ImuSample, PositionSample, VelocitySample
from groundstation.core.velocity_bias import BiasState
from groundstation.flight.records import FlowResult
from groundstation.ports import VideoFrame

LATENCY_REFRESH_S = 2.0
EXCITATION_REFRESH_S = 0.5
"""the latency is re-estimated this often while the latency excitation runs (it ends once
confident: sooner looks end it sooner)"""
FROZEN_D_FACTOR = 3.0
"""the frozen-video test bounds the distance by this many times the estimate plus 3 sigma"""


class VisionChain:
    def __init__(self, cfg: Config) -> None:
        self.cfg = cfg
        e = cfg.estimator
        self.estimator = TerrainEstimator(e.params(), history_s=e.history_s, max_flow_age_s=e.max_flow_age_s)
        self.history = self.estimator.history
        self._fe_params = cfg.frontend.params(cfg.window)
        self.frontend: FlowFrontEnd | None = None
        self.latency = LatencyEstimator(latency_params(cfg.video))
        self._lat_est: LatencyEstimate | None = None
        self._lat_t = -1e18
        self._lat_measured: tuple[float, LatencyEstimate] | None = None
        """(time, estimate) of the newest confident estimate: kept when later ones are not
        confident (a smooth follow after the excitation), replaced by the next confident one"""
        self.latency_s = cfg.video.latency_s
        self.frame_clock = FrameClock(1.0 / cfg.video.frame_rate_hz)
        self.rejected = 0
        """flow measurements the estimator refused (innovation gate)"""
        self._d_bound_m: float | None = None
        """a generous upper bound of the distance (from the last valid estimate), for the frozen
        test of the front-end; None while there is no valid estimate"""
        a = np.radians(cfg.control.course_deg)
        self.course_ned = np.array([np.cos(a), np.sin(a), 0.0])

    # --- inputs -------------------------------------------------------------------------------

    def add_attitude(self, s: AttitudeSample) -> None:
        self.estimator.add_attitude(s)

    def add_imu(self, s: ImuSample) -> None:
        self.estimator.add_imu(s)
        self.latency.add_gyro(s.t_meas_s, s.gyro_frd)

    def add_velocity(self, s: VelocitySample) -> None:
        self.estimator.add_velocity(s)

    def add_position(self, s: PositionSample) -> None:
        """Checks the velocity source (estimator.velocity_bias); ignored when that is off."""
        if self.cfg.estimator.velocity_bias:
            self.estimator.add_position(s)

    @property
    def bias(self) -> BiasState | None:
        """The velocity-bias filter's newest state (None without a position source)."""
        s = self.estimator.state
        return None if s is None else s.bias

    def debiased(self, v_ned: NDArray[np.float64] | None) -> NDArray[np.float64] | None:
        """``v_ned`` minus the velocity source's estimated bias (as it is without a position)."""
        b = self.bias
        if v_ned is None or b is None:
            return v_ned
        return np.asarray(v_ned, dtype=float) - b.x[3:]

    def _camera_for(self, image: np.ndarray) -> FlowFrontEnd:
        h, w = image.shape[:2]
        if self.frontend is None or (self.frontend.camera.width_px, self.frontend.camera.height_px) != (w, h):
            self.frontend = FlowFrontEnd(self._fe_params, self.cfg.camera.model_at(w, h))
        return self.frontend

    def attitude_pending(self, frame: VideoFrame, t_s: float) -> bool:
        """True while ``frame`` should wait (at ground time ``t_s``) for the attitude at its capture
        time rather than go ``no_attitude``. The attitude comes stamped with its measurement time
        on the ground clock, the frame with its arrival; when the vehicle's messages are delivered
        late (a machine too busy for the simulator to keep real time: 0.1-0.4 s, issue 14 §6),
        the newest attitude can be older than the frame's capture time by more than the history
        extrapolates, and the attitude that covers it comes soon after. A frame the history
        reaches (extrapolating) never waits, so a timely flight runs as before; none waits longer
        than ``video.attitude_wait_s`` after its arrival, nor while there is no attitude at all."""
        wait = self.cfg.video.attitude_wait_s
        last = self.history.t_last_s
        if wait <= 0.0 or last is None or t_s - frame.t_recv_s >= wait:
            return False
        return self._capture_time(frame, peek=True) > last + self.history.max_extrapolation_s

    def _capture_time(self, frame: VideoFrame, peek: bool = False) -> float:
        """Arrival (de-jittered) minus the latency; ``peek``: without taking the frame in."""
        t = frame.t_recv_s
        if self.cfg.video.smooth_timestamps:
            fc = self.frame_clock
            t = fc.peek(frame.seq, t) if peek else fc.smooth(frame.seq, t)
        return t - self.latency_s

    def add_frame(self, frame: VideoFrame, v_ned: NDArray[np.float64] | None,
                  to_estimator: bool = True) -> FlowResult:
        """Measure the flow up to ``frame``; usable measurements go into the estimator.

        ``to_estimator=False`` (the latency excitation): the measurement feeds the latency
        estimate only, and is usable on the front-end's inliers and coverage alone. Its
        de-rotation rests on the latency being measured: with 70 ms wrong, the oscillation's
        angular acceleration leaves ~0.1 rad/s of rotation in the flow, which the estimator's gate
        would rightly refuse (and the hover's flow failsafe would then hold)."""
        t = frame.t_recv_s
        lat = self.latency_s
        t_cap = self._capture_time(frame)
        fe = self._camera_for(frame.image)
        meas = fe.process(frame.image, t_cap, self.history, v_ned=v_ned, course_ned=self.course_ned,
                          seq=frame.seq, d_bound_m=self._d_bound_m)
        ok = False
        if meas is not None:
            self.latency.add_image_rate(meas.t0_s + lat, meas.t1_s + lat, meas.omega_img_frd)
            fs = self.cfg.failsafe
            ok = meas.inliers >= fs.min_inliers and meas.coverage >= fs.min_coverage
            if ok and to_estimator:
                info = self.estimator.add_flow(meas)
                if info is not None and not info.accepted:
                    self.rejected += 1
                    ok = False
        return FlowResult(seq=frame.seq, t_recv_s=t, t_capture_s=t_cap, latency_s=lat,
                          status=fe.status.value, measurement=meas, usable=ok)

    def restart_latency(self) -> None:
        """The latency excitation begins: the online estimate starts from its data alone (the
        estimate in use, measured or configured, stays until a new one is confident)."""
        self.latency.clear()

    def refresh_latency(self, t_s: float, exciting: bool = False) -> None:
        """Every ``LATENCY_REFRESH_S`` (``EXCITATION_REFRESH_S`` while ``exciting``; frame arrival
        time ``t_s``), re-estimate the video latency
        from the gyro and the image rotation; the loop calls it after the command is sent, so that
        the correlation (milliseconds) never delays a command. The next frame uses the new value.
        A confident estimate stays in use until the next confident one: the rotation it needs
        (the excitation before engage) is over long before the flight is."""
        if t_s - self._lat_t >= (EXCITATION_REFRESH_S if exciting else LATENCY_REFRESH_S):
            self._lat_t = t_s
            self._lat_est = self.latency.estimate()
            if self._lat_est.confident:
                self._lat_measured = (t_s, self._lat_est)
            kept = None if self._lat_measured is None else self._lat_measured[1]
            self.latency_s = choose_latency(self.cfg.video.latency_s, kept, self.cfg.video.latency_online)

    # --- outputs ------------------------------------------------------------------------------

    def estimate(self, t_s: float) -> TerrainEstimate | None:
        """The terrain state predicted to ``t_s`` (the loop asks once per iteration)."""
        est = self.estimator.estimate(t_s, heading_ned=self.course_ned)
        if est is not None and est.valid and est.d_m > 2.0 * self.cfg.estimator.d_min_m:
            self._d_bound_m = FROZEN_D_FACTOR * (est.d_m + 3.0 * est.d_sigma_m)
        elif est is not None and est.valid:  # at its lower clamp: no bound to trust
            self._d_bound_m = None
        return est

    @property
    def latency_status(self) -> LatencyStatus:
        """The latency in use: measured (the newest confident estimate) or configured only."""
        v = self.cfg.video
        m = self._lat_measured
        measured = m is not None and v.latency_online
        return LatencyStatus(
            latency_s=self.latency_s, configured_s=v.latency_s, measured=measured,
            estimate=self._lat_est, measured_sigma_s=m[1].sigma_s if measured and m else None,
            t_measured_s=m[0] if measured and m else None, online=v.latency_online)

    @property
    def latency_confidence(self) -> float | None:
        return None if self._lat_est is None else float(self._lat_est.confidence)


