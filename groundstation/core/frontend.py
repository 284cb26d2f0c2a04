"""Vision front-end: pyramidal LK on the spherical observation windows -> FlowMeasurement (pure).

For each new frame (time of capture passed in) and the previous one:

1. N points uniform in area on the cap of half-angle theta0 around each window axis (by default the
   inertial vertical seen in the body frame at the first capture, ``eta = R(t0)ᵀ e3``; more axes
   tilted towards the course for the slope), projected through the calibrated camera;
2. their positions in the second frame predicted from the relative rotation between the two
   capture times (one fit of every attitude and gyro sample around them,
   :mod:`groundstation.core.attitude_fit`; the history's Hermite curve with ``fuse_attitude`` off)
   plus the previous translational flow, and tracked with ``cv2.calcOpticalFlowPyrLK`` started
   there (``OPTFLOW_USE_INITIAL_FLOW``);
3. a forward-backward check: the worst-matched tracked points (``fb_fraction`` of them, ranked
   by LK's patch error) are tracked back from the inverse prediction and kept when they return
   within ``fb_max_px`` of where they started;
4. conversion to the sphere and de-rotation by the relative rotation (``derotate_discrete``: both
   observations in the mid-rotation body frame, no Omega×p linearisation); with
   ``refine_rotation`` the rate the attitude missed is fitted jointly with the flow on the main
   window (:mod:`groundstation.core.rotation_refine`) and removed;
5. the fits (:mod:`groundstation.core.windowfit`): per window the robust point-wise fit of eq. (7)
   and the paper's window average (eq. 10) with the gain tensor; over all windows the full planar
   flow matrix M = V nᵀ (the estimator's measurement: it holds the slope independently of the
   vertical velocity); with the velocity known, the plane fit n = eta/d.

The number of pyramid levels adapts to the prediction error of the previous pair (a good
gyro prediction needs few levels), with a retry at full depth when tracking collapses.
No clock reads: time comes in with each frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from groundstation.core.camera import CameraModel, SphereProjector
from groundstation.core.flow import derotate_discrete
from groundstation.core.frames import E3, normalize, rot_z_to, so3_log
from groundstation.core.frontend_params import FrontEndParams
from groundstation.core.history import AttitudeHistory
from groundstation.core.measurement import FlowMeasurement, FrontEndStatus
from groundstation.core.pointfit import kabsch, translational_flow
from groundstation.core.rotation_refine import refine_rotation
from groundstation.core.window import cap_points_local
from groundstation.core.windowfit import fit_windows

Arr = NDArray[np.float64]
_EYE = np.eye(3)

__all__ = ["FlowFrontEnd", "FrontEndParams", "FrontEndStats"]


@dataclass
class FrontEndStats:
    frames: int = 0
    measurements: int = 0
    by_status: dict[str, int] = field(default_factory=dict)
    retries: int = 0
    """forward passes redone at full pyramid depth"""
    last_levels: int = 0
    last_prediction_error_px: float = float("nan")
    """90th percentile of |tracked - predicted| of the last pair"""
    last_rotation_correction_rad_s: Arr = field(default_factory=lambda: np.zeros(3))
    """the rate the image refinement added to the attitude's (``refine_rotation``), mid frame"""


@dataclass(frozen=True, eq=False)
class _Frame:
    image: NDArray[np.uint8]
    t_s: float
    seq: int


def _as_grey(image: NDArray[np.uint8]) -> NDArray[np.uint8] | None:
    a = np.asarray(image)
    if a.dtype != np.uint8 or a.size == 0:
        return None
    if a.ndim == 3 and a.shape[2] == 3:
        return np.asarray(cv2.cvtColor(a, cv2.COLOR_BGR2GRAY), dtype=np.uint8)
    if a.ndim == 3 and a.shape[2] == 1:
        a = a[:, :, 0]
    if a.ndim != 2:
        return None
    return np.ascontiguousarray(a)


class FlowFrontEnd:
    """Turns consecutive frames into :class:`FlowMeasurement` values; keeps the previous frame.

    ``camera`` is the calibrated model of the image size that :meth:`process` receives.
    """

    def __init__(self, params: FrontEndParams, camera: CameraModel) -> None:
        self.params = params
        self.camera = camera
        self._cap = cap_points_local(params.n_points, params.theta0_rad)
        self._proj = SphereProjector(camera, params.border_px)
        n_win = 1 + len(params.extra_zenith_rad)
        self._wid = np.repeat(np.arange(n_win), params.n_points)
        """window index of each sampled point"""
        self._win = (params.lk_win_px, params.lk_win_px)
        self._prev: _Frame | None = None
        self._last: _Frame | None = None
        """in a freeze: the last frame received (else None)"""
        self._x_prev_ned: tuple[float, Arr, Arr] | None = None
        """(t, w_ned, axis_ned) of the last measurement's main window, for the prediction"""
        self._levels = params.lk_levels
        self.status = FrontEndStatus.FIRST_FRAME
        self.stats = FrontEndStats()
        p = params
        self._criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, p.lk_iterations,
                          p.lk_epsilon_px)

    def reset(self) -> None:
        self._prev = None
        self._last = None
        self._x_prev_ned = None
        self._levels = self.params.lk_levels

    def _set(self, status: FrontEndStatus) -> None:
        self.status = status
        self.stats.by_status[status.value] = self.stats.by_status.get(status.value, 0) + 1

    # --- public -----------------------------------------------------------------------------------

    def process(self, image: NDArray[np.uint8], t_capture_s: float, history: AttitudeHistory, *,
                v_ned: ArrayLike | None = None, window_axis_ned: ArrayLike | None = None,
                course_ned: ArrayLike | None = None, seq: int = -1,
                d_bound_m: float | None = None) -> FlowMeasurement | None:
        """The flow between the previous frame and this one, or None (see :attr:`status`).

        ``t_capture_s``: capture time on the ground clock (arrival - video latency).
        ``history``: attitude and body rate at any recent time.
        ``v_ned``: the velocity at the mid-time, when known (enables the plane fit n = eta/d).
        ``window_axis_ned``: the main window's axis (default e3: the inertial vertical; pass the
        estimated terrain normal to centre the window on it).
        ``course_ned``: direction towards which extra windows tilt (default the heading).
        ``d_bound_m``: a generous upper bound of the distance to the terrain (e.g. a few times the
        estimate); with ``v_ned`` it says how far the image must at least move (frozen test).

        A frame identical to the previous one, or one whose points stood still while the gyro,
        the last flow or the velocity say they must have moved, starts a freeze (``FROZEN``, no
        measurement); it lasts until a frame moves against the one before it (see
        :meth:`_while_frozen`).
        """
        self.stats.frames += 1
        grey = _as_grey(image)
        cam = self.camera
        if grey is None or grey.shape != (cam.height_px, cam.width_px):
            self._set(FrontEndStatus.BAD_IMAGE)
            return None
        if float(cv2.meanStdDev(grey[::4, ::4])[1][0, 0]) < self.params.min_contrast:
            self._prev = None  # nothing to pair the next frame with
            self._x_prev_ned = None
            self._set(FrontEndStatus.NO_TEXTURE)
            return None
        t1 = float(t_capture_s)
        new = _Frame(grey, t1, seq)
        if self._last is not None:
            self._while_frozen(new, history, v_ned, window_axis_ned, course_ned, d_bound_m)
            return None
        if self._prev is not None and np.array_equal(grey, self._prev.image):
            self._freeze(new)
            return None
        prev, self._prev = self._prev, new
        if prev is None:
            self._set(FrontEndStatus.FIRST_FRAME)
            return None
        dt = t1 - prev.t_s
        if not 0.0 < dt <= self.params.max_dt_s:
            self._x_prev_ned = None
            self._set(FrontEndStatus.GAP)
            return None
        pair = self._attitudes(history, prev.t_s, t1)
        if pair is None:
            self._set(FrontEndStatus.NO_ATTITUDE)
            return None
        R0, R1 = pair
        meas = self._measure(prev, new, R0, R1, v_ned, window_axis_ned, course_ned, d_bound_m)
        if meas is None and self.status is FrontEndStatus.FROZEN:
            self._freeze(new)
        if meas is not None:
            self.stats.measurements += 1
            self._x_prev_ned = (meas.t_meas_s, meas.w_ned, meas.direction_ned)
        return meas

    def _freeze(self, last: _Frame) -> None:
        """Frozen video: from now on each frame is tested against the one before it."""
        self._last = last
        self._prev = None
        self._x_prev_ned = None
        self._set(FrontEndStatus.FROZEN)

    def _while_frozen(self, new: _Frame, history: AttitudeHistory, v_ned: ArrayLike | None,
                      axis_ned: ArrayLike | None, course_ned: ArrayLike | None,
                      d_bound_m: float | None) -> None:
        """In a freeze, each frame against the one before it. The first that moves ends the
        freeze without a measurement (it pairs with old content) and is the next one's reference.
        A pair that cannot be tested (a gap, no attitude) keeps the freeze."""
        last, self._last = self._last, new
        assert last is not None
        still = np.array_equal(new.image, last.image)
        if not still:
            dt = new.t_s - last.t_s
            pair = self._attitudes(history, last.t_s, new.t_s)
            if not 0.0 < dt <= self.params.max_dt_s or pair is None:
                still = True
            else:
                self._measure(last, new, *pair, v_ned, axis_ned, course_ned, d_bound_m)
                still = self.status is FrontEndStatus.FROZEN
        if not still:
            self._last = None
            self._prev = new
        self._set(FrontEndStatus.FROZEN)

    # --- internals
    # ---------------------------------------------------------------------------------

    def _attitudes(self, history: AttitudeHistory, t0: float, t1: float) -> tuple[Arr, Arr] | None:
        p = self.params
        return history.pair(t0, t1, fused=p.fuse_attitude, gyro_sigma_rad_s=p.gyro_sigma_rad_s,
                            attitude_walk_rad_rthz=p.attitude_walk_rad_rthz)

    def _axes(self, R0: Arr, axis_ned: ArrayLike | None, course_ned: ArrayLike | None) -> list[Arr]:
        main = E3.copy() if axis_ned is None else normalize(axis_ned)
        axes = [main]
        if self.params.extra_zenith_rad:
            c = R0[:, 0] if course_ned is None else np.asarray(course_ned, dtype=float)
            c = c - (c @ main) * main
            nc = float(np.linalg.norm(c))
            c = c / nc if nc > 1e-9 else rot_z_to(main)[:, 0]
            for z in self.params.extra_zenith_rad:
                axes.append(np.cos(z) * main + np.sin(z) * c)
        return axes

    def _lk(self, f0: _Frame, f1: _Frame, uv0: Arr, guess: Arr,
            levels: int) -> tuple[Arr, NDArray[np.bool_], NDArray[np.float32]]:
        nxt, st, err = cv2.calcOpticalFlowPyrLK(
            f0.image, f1.image, uv0.astype(np.float32), guess.astype(np.float32),
            winSize=self._win, maxLevel=levels, criteria=self._criteria,
            flags=cv2.OPTFLOW_USE_INITIAL_FLOW, minEigThreshold=self.params.lk_min_eig)
        status: NDArray[np.bool_] = st.ravel().view(np.bool_)
        patch_err: NDArray[np.float32] = np.asarray(err, dtype=np.float32).ravel()
        return nxt.astype(np.float64), status, patch_err

    def _track(self, f0: _Frame, f1: _Frame, uv0: Arr, guess: Arr, ok: NDArray[np.bool_],
               levels: int) -> tuple[Arr, NDArray[np.bool_], NDArray[np.float32]]:
        """LK for the points ``ok`` (NaN, False and inf for the others), in one call: new
        positions, status and patch error (mean absolute grey difference)."""
        if ok.all():
            return self._lk(f0, f1, uv0, guess, levels)
        uv1 = np.full_like(uv0, np.nan)
        st = np.zeros(len(uv0), dtype=bool)
        err = np.full(len(uv0), np.inf, dtype=np.float32)
        if ok.any():
            uv1[ok], st[ok], err[ok] = self._lk(f0, f1, uv0[ok], guess[ok], levels)
        return uv1, st, err

    def _levels_for(self, err_px: float) -> int:
        """Pyramid levels for a prediction error: LK at level L converges for ~win/4 * 2^L px."""
        p = self.params
        if not p.adaptive_levels:
            return p.lk_levels
        basin = p.lk_win_px / 4.0
        if not np.isfinite(err_px):
            return p.lk_levels
        need = int(np.ceil(np.log2(max(err_px, 1e-3) * 1.5 / basin))) if err_px * 1.5 > basin else 0
        return int(np.clip(need, 0, p.lk_levels))

    def _measure(self, f0: _Frame, f1: _Frame, R0: Arr, R1: Arr, v_ned: ArrayLike | None,
                 axis_ned: ArrayLike | None, course_ned: ArrayLike | None,
                 d_bound_m: float | None = None) -> FlowMeasurement | None:
        p = self.params
        proj = self._proj
        dt = f1.t_s - f0.t_s
        R01 = R0.T @ R1  # R_b0_b1
        axes = self._axes(R0, axis_ned, course_ned)
        # 1. cap points around each axis, in the body frame at t0 (all windows at once)
        n = p.n_points
        P_all = np.concatenate([self._cap @ rot_z_to(R0.T @ a).T for a in axes])
        uv_all, vis_all = proj.project(P_all)
        n_vis = [int(np.count_nonzero(vis_all[k * n:(k + 1) * n])) for k in range(len(axes))]
        if n_vis[0] < max(p.min_points, p.min_coverage * n):
            self._set(FrontEndStatus.WINDOW_OUTSIDE)
            return None
        P0 = P_all[vis_all]
        uv0 = uv_all[vis_all]
        wid = self._wid[:len(P_all)][vis_all]
        # 2. prediction: exact rotation plus the previous translational flow
        trans_b0: Arr | None = None
        if p.predict_translation and self._x_prev_ned is not None:
            t_prev, w_prev_ned, axis_prev_ned = self._x_prev_ned
            if f0.t_s - t_prev <= 2.0 * p.max_dt_s:
                trans_b0 = translational_flow(P0, R0.T @ axis_prev_ned, R0.T @ w_prev_ned) * dt
        if trans_b0 is None:
            Q1 = P0
        else:
            Q1 = P0 + trans_b0
            Q1 /= np.sqrt(np.einsum("ij,ij->i", Q1, Q1))[:, None]
        R_pred = R01 if p.predict_rotation else _EYE
        uv1_pred, ok = proj.project(Q1 @ R_pred)  # rows: R_b1_b0 q = q @ R01
        levels = self._levels_for(self.stats.last_prediction_error_px)
        uv1, st, err = self._track(f0, f1, uv0, uv1_pred, ok, levels)
        if levels < p.lk_levels and ok.any() and np.count_nonzero(st[ok]) < 0.5 * np.count_nonzero(
                ok):
            self.stats.retries += 1
            levels = p.lk_levels
            uv1, st, err = self._track(f0, f1, uv0, uv1_pred, ok, levels)
        lk_failed = int(np.count_nonzero(ok & ~st))
        good = ok & st & proj.inside(uv1)  # NaN pixels are not inside
        idx = np.flatnonzero(good)
        if len(idx):
            d = uv1[idx] - uv1_pred[idx]
            e = np.einsum("ij,ij->i", d, d)
            k = int(0.9 * (len(e) - 1))
            self.stats.last_prediction_error_px = float(np.sqrt(np.partition(e, k)[k]))
        self.stats.last_levels = levels
        # 3. forward-backward check from the inverse prediction, on the worst-matched points
        P1_good = proj.unproject(uv1[idx])
        fb_rejected = 0
        if p.fb_check and len(idx):
            n_back = int(np.ceil(p.fb_fraction * len(idx)))
            jb = (np.arange(len(idx)) if n_back >= len(idx)
                  else np.argpartition(err[idx], len(idx) - n_back)[len(idx) - n_back:])
            ib = idx[jb]
            back = P1_good[jb] @ R_pred.T  # rows: R_b0_b1 p1
            if trans_b0 is not None:
                back -= trans_b0[ib]  # minus the translation
                back /= np.sqrt(np.einsum("ij,ij->i", back, back))[:, None]
            uvb_pred, okb = proj.project(back)
            back_levels = self._levels_for(self.stats.last_prediction_error_px)
            uvb, stb, _ = self._track(f1, f0, uv1[ib], uvb_pred, okb, back_levels)
            db = uvb - uv0[ib]
            with np.errstate(invalid="ignore"):
                fb_ok = okb & stb & (np.einsum("ij,ij->i", db, db) <= p.fb_max_px ** 2)
            fb_rejected = int(len(fb_ok) - np.count_nonzero(fb_ok))
            if fb_rejected:
                keep = np.ones(len(idx), dtype=bool)
                keep[jb[~fb_ok]] = False
                idx, P1_good = idx[keep], P1_good[keep]
        # 4. de-rotation into the mid-rotation frame
        gi = idx
        if len(gi) < p.min_points:
            self._set(FrontEndStatus.TOO_FEW_POINTS)
            return None
        if self._stood_still(uv0[gi], uv1[gi], uv1_pred[gi], P0[gi], R0, v_ned, dt, d_bound_m):
            self._set(FrontEndStatus.FROZEN)
            return None
        P0_good = P0[gi]
        Pm, Fm, Rm = derotate_discrete(P0_good, P1_good, R0, R1, dt)
        if p.refine_rotation:  # the rotation the attitude missed, from the main window's points
            main = wid[gi] == 0
            ref = refine_rotation(Pm[main], Fm[main], Rm.T @ axes[0], p.rotation_prior_sigma_rad_s,
                                  huber_k=p.huber_k, reject_k=p.reject_k,
                                  iterations=p.irls_iterations)
            if ref is not None:
                Fm = Fm - np.cross(Pm, ref.delta_omega_frd)
                self.stats.last_rotation_correction_rad_s = ref.delta_omega_frd
        omega_img = so3_log(kabsch(P1_good, P0_good)) / dt
        omega_hist = so3_log(R01) / dt
        # 5. fits per window, the flow matrix, the plane normal (core.windowfit)
        fits = fit_windows(p, axes, Pm, Fm, Rm, wid[gi], n_vis, course_ned, R0, v_ned)
        if fits is None:
            self._set(FrontEndStatus.TOO_FEW_POINTS)
            return None
        self._set(FrontEndStatus.OK)
        return FlowMeasurement(
            t_meas_s=0.5 * (f0.t_s + f1.t_s), t0_s=f0.t_s, t1_s=f1.t_s, windows=fits.windows,
            R_ned_frd=Rm, omega_frd=omega_hist, omega_img_frd=omega_img, uv0_px=uv0[gi],
            uv1_px=uv1[gi], inlier_px=fits.inliers, n_fit_ned=fits.n_fit_ned,
            n_fit_cov_ned=fits.n_fit_cov_ned, M_ned=fits.M_ned, M_cov_ned=fits.M_cov_ned,
            v_ned_used=fits.v_ned_used, fb_rejected=fb_rejected, lk_failed=lk_failed, seq0=f0.seq,
            seq1=f1.seq)

    def _stood_still(self, uv0: Arr, uv1: Arr, uv1_pred: Arr, P0: Arr, R0: Arr,
                     v_ned: ArrayLike | None, dt: float, d_bound_m: float | None) -> bool:
        """The points moved (median) less than ``frozen_ratio`` of the motion predicted: from the
        gyro and the last flow (the LK prediction), or from the velocity over at most
        ``d_bound_m``, whichever is larger."""
        p = self.params
        moved = float(np.median(np.linalg.norm(uv1 - uv0, axis=1)))
        expected = float(np.median(np.linalg.norm(uv1_pred - uv0, axis=1)))
        if v_ned is not None and d_bound_m is not None and d_bound_m > 0.0:
            v_b = R0.T @ np.asarray(v_ned, dtype=float)
            # translational flow of a point seen along p: (v - <v, p> p) / range, range <= d/<p, e>
            # for a plane at d below; bounded below by its component across the line of sight
            v_perp = v_b - np.outer(P0 @ v_b, np.ones(3)) * P0
            f_px = 0.5 * (self.camera.fx + self.camera.fy)
            speed = np.maximum(np.linalg.norm(v_perp, axis=1) - p.frozen_speed_margin_mps, 0.0)
            flow_px = speed * dt * f_px / d_bound_m
            expected = max(expected, float(np.median(flow_px)))
        return expected >= p.frozen_min_expected_px and moved < p.frozen_ratio * expected
