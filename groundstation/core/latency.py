"""Online estimate of the video latency from the gyro and the rotational image flow (pure).

The image shows at its arrival time ``t_a`` the rotation that happened at the capture time
``t_a - L``. Each pair of frames gives the mean rotation rate seen in the image between its arrivals
(``FlowMeasurement.omega_img_frd``); the gyro (IMU ``t_meas_s`` on the ground clock) gives the body
rate. L is the shift that maximises the normalised cross-correlation of the two, pooled over the
three
axes, with the gyro averaged over the same (shifted) interval as the image rate. The estimate comes
with the peak correlation, the excitation (gyro rate spread), a standard error from the peak's
curvature and a ``confident`` flag; the application uses it only when confident
(:func:`choose_latency`).

Convention: ``t_capture = t_arrival - L`` (L > 0 when the video arrives late).
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

Arr = NDArray[np.float64]


COARSE = 5
"""the coarse search takes every fifth latency of the grid"""


@dataclass(frozen=True)
class LatencyParams:
    window_s: float = 20.0
    """data kept for the correlation"""
    min_latency_s: float = -0.1
    """negative values are searched too: a clock-offset error can make the video look early"""
    max_latency_s: float = 0.4
    step_s: float = 0.002
    """search grid step (refined by a parabola through the peak)"""
    min_pairs: int = 60
    min_correlation: float = 0.8
    min_excitation_rad_s: float = 0.15
    """RMS of the gyro rate (about its mean) needed for a confident estimate"""
    max_sigma_s: float = 0.01
    """standard error above which the estimate is not confident"""

    def __post_init__(self) -> None:
        if not self.min_latency_s < self.max_latency_s:
            raise ValueError("need min_latency_s < max_latency_s")
        if self.step_s <= 0.0 or self.window_s <= 0.0:
            raise ValueError("step_s and window_s must be > 0")


@dataclass(frozen=True)
class LatencyEstimate:
    latency_s: float
    """the estimate (nan when there is not enough data)"""
    sigma_s: float
    """standard error from the curvature of the correlation peak"""
    correlation: float
    """peak normalised cross-correlation (pooled over axes)"""
    excitation_rad_s: float
    """RMS gyro rate about its mean over the data used"""
    n_pairs: int
    confidence: float
    """0..1: correlation, weighted down for low excitation and few pairs"""
    confident: bool


def choose_latency(configured_s: float, estimate: LatencyEstimate | None,
                   use_online: bool) -> float:
    """The latency to use: the online estimate when enabled and confident, else the configured."""
    if use_online and estimate is not None and estimate.confident:
        return estimate.latency_s
    return configured_s


class LatencyEstimator:
    """Collects gyro readings and image rotation rates; :meth:`estimate` on demand."""

    def __init__(self, params: LatencyParams | None = None) -> None:
        self.params = params or LatencyParams()
        self._gt: list[float] = []
        self._gw: list[Arr] = []
        self._img: list[tuple[float, float, Arr]] = []

    def add_gyro(self, t_meas_s: float, omega_frd: ArrayLike) -> None:
        t = float(t_meas_s)
        w = np.asarray(omega_frd, dtype=float)
        if not np.all(np.isfinite(w)) or not np.isfinite(t):
            return
        i = bisect.bisect_left(self._gt, t)
        if i < len(self._gt) and self._gt[i] == t:
            self._gw[i] = w
        else:
            self._gt.insert(i, t)
            self._gw.insert(i, w)
        self._prune()

    def add_image_rate(self, t0_arrival_s: float, t1_arrival_s: float,
                       omega_img_frd: ArrayLike) -> None:
        """The mean rotation rate seen between frames that arrived at t0 and t1 (ground clock)."""
        w = np.asarray(omega_img_frd, dtype=float)
        if not (t1_arrival_s > t0_arrival_s and np.all(np.isfinite(w))):
            return
        self._img.append((float(t0_arrival_s), float(t1_arrival_s), w))
        self._prune()

    def clear(self) -> None:
        """Forget the data so far (the latency excitation starts a fresh window: the quiet hover
        before it would only dilute its rotation below the excitation floor)."""
        self._gt.clear()
        self._gw.clear()
        self._img.clear()

    def _prune(self) -> None:
        newest = max(self._gt[-1] if self._gt else -np.inf,
                     self._img[-1][1] if self._img else -np.inf)
        lim = newest - self.params.window_s - self.params.max_latency_s
        cut = bisect.bisect_left(self._gt, lim)
        if cut:
            del self._gt[:cut], self._gw[:cut]
        while self._img and self._img[0][0] < lim + self.params.max_latency_s:
            self._img.pop(0)

    def estimate(self) -> LatencyEstimate:
        p = self.params
        nan = LatencyEstimate(float("nan"), float("nan"), 0.0, 0.0, 0, 0.0, False)
        if len(self._gt) < 4 or len(self._img) < 8:
            return nan
        gt = np.array(self._gt)
        gw = np.array(self._gw)
        # cumulative integral of the piecewise-linear gyro signal at its samples
        C = np.vstack([np.zeros((1, 3)),
                       np.cumsum(0.5 * (gw[1:] + gw[:-1]) * np.diff(gt)[:, None], axis=0)])
        a0 = np.array([s[0] for s in self._img])
        a1 = np.array([s[1] for s in self._img])
        y = np.array([s[2] for s in self._img])
        use = (a0 - p.max_latency_s >= gt[0]) & (a1 - p.min_latency_s <= gt[-1])
        n = int(use.sum())
        if n < 8:
            return nan
        a0, a1, y = a0[use], a1[use], y[use]
        taus = np.arange(p.min_latency_s, p.max_latency_s + 0.5 * p.step_s, p.step_s)

        def corr(t: np.ndarray) -> np.ndarray:
            """Correlation of the image rate with the gyro's mean rate shifted by each latency."""
            q0 = (a0[None, :] - t[:, None]).ravel()
            q1 = (a1[None, :] - t[:, None]).ravel()
            dt = (a1 - a0)[None, :]
            X = np.empty((len(t), n, 3))
            for k in range(3):
                X[:, :, k] = (np.interp(q1, gt, C[:, k]) - np.interp(q0, gt, C[:, k])).reshape(
                    len(t), n) / dt
            yc = y - y.mean(axis=0)
            Xc = X - X.mean(axis=1, keepdims=True)
            num = np.einsum("tik,ik->t", Xc, yc)
            den = np.sqrt(np.einsum("tik,tik->t", Xc, Xc) * float(np.sum(yc * yc)))
            return np.where(den > 0, num / np.maximum(den, 1e-300), 0.0)

        # coarse to fine: every COARSE-th latency first, then the full grid around the best one
        # (a fifth of the work; the whole grid when the peak sits at the edge of the fine part)
        r = np.full(len(taus), -np.inf)
        coarse = np.arange(0, len(taus), COARSE)
        r[coarse] = corr(taus[coarse])
        ic = int(coarse[int(np.argmax(r[coarse]))])
        lo, hi = max(ic - 2 * COARSE, 0), min(ic + 2 * COARSE + 1, len(taus))
        r[lo:hi] = corr(taus[lo:hi])
        i = int(np.argmax(r))
        if (i - 1 < lo and lo > 0) or (i + 1 >= hi and hi < len(taus)):
            r = corr(taus)
            i = int(np.argmax(r))
        tau = float(taus[i])
        r_pk = float(r[i])
        interior = 0 < i < len(taus) - 1
        curv = 0.0
        if interior:
            r_m, r_p = float(r[i - 1]), float(r[i + 1])
            curv = (r_p - 2.0 * r_pk + r_m) / p.step_s**2
            if curv < 0.0:
                off = 0.5 * (r_m - r_p) / (r_m - 2.0 * r_pk + r_p)
                tau += float(np.clip(off, -1.0, 1.0)) * p.step_s
                r_pk = r_pk - 0.25 * (r_m - r_p) * off
        sigma = float("inf")
        if curv < 0.0 and r_pk > 0.0:
            sigma = float(np.sqrt(max(1.0 - r_pk**2, 1e-12) / (n * r_pk * -curv)))
        g_use = (gt >= a0.min() - p.max_latency_s) & (gt <= a1.max())
        exc = float(np.sqrt(np.mean(np.sum((gw[g_use] - gw[g_use].mean(axis=0)) ** 2, axis=1))))
        conf = max(0.0, r_pk) * min(1.0, exc / p.min_excitation_rad_s) * min(1.0, n / p.min_pairs)
        confident = bool(interior and r_pk >= p.min_correlation and exc >= p.min_excitation_rad_s
                         and n >= p.min_pairs and sigma <= p.max_sigma_s)
        return LatencyEstimate(latency_s=tau, sigma_s=sigma, correlation=r_pk,
                               excitation_rad_s=exc, n_pairs=n, confidence=float(conf),
                               confident=confident)


@dataclass(frozen=True)
class LatencyStatus:
    """Which video latency the flight uses, and why: "measured" (a confident online estimate, the
    newest one kept until another replaces it) or "configured only"."""

    latency_s: float
    """the latency in use"""
    configured_s: float
    measured: bool
    """the latency in use is the online estimate (confident at ``t_measured_s``)"""
    estimate: LatencyEstimate | None
    """the newest estimate (confident or not); None before the first"""
    measured_sigma_s: float | None = None
    t_measured_s: float | None = None
    """ground time of the confident estimate in use"""
    online: bool = True
    """video.latency_online: the estimate may replace the configured value"""

    @property
    def source(self) -> str:
        return "measured" if self.measured else "configured only"

    def text(self) -> str:
        """``"measured 151 ms ± 1.2 ms (configured 80 ms)"`` or ``"configured only: 80 ms (...)"``."""
        if self.measured:
            sig = "" if self.measured_sigma_s is None else f" ± {self.measured_sigma_s * 1e3:.1f} ms"
            conf = f"configured {self.configured_s * 1e3:.0f} ms"
            return f"measured {self.latency_s * 1e3:.0f} ms{sig} ({conf})"
        e = self.estimate
        if not self.online:
            why = "online estimate off (video.latency_online = false)"
        elif e is None or e.n_pairs == 0:
            why = "no estimate yet"
        else:
            why = (f"estimate not confident: {e.latency_s * 1e3:.0f} ms, correlation "
                   f"{e.correlation:.2f}, rotation {e.excitation_rad_s:.3f} rad/s RMS")
        return f"configured only: {self.configured_s * 1e3:.0f} ms ({why})"
