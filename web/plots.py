"""Live plots (uplot): d with d*, ground speed with v*, w_x with ω*, w_z, thrust and tilt over a
sliding window.

Samples go into a fixed-size ring of float64 columns (one row per new snapshot); a refresh sends the
rows inside the window. A value that is not valid (an estimate on the ground, without usable flow or
attitude) or not in force (no command streamed) is NaN, never a number: uplot leaves it out of its
auto-range and draws nothing for it (viser hands it Float64Arrays, where there is no null: uplot
then joins the two valid ends of a gap with a straight line once valid values resume in view;
see :func:`plot_columns` for a series all NaN in the window). uplot's auto-range fails when the
first sample in view is NaN (the whole plot blank, axes included: seen in chromium with viser
1.1.1, the d and w_x plots while an invalid stretch scrolled out of the window), so the y range is
set here (:func:`y_range`), rounded so that it is sent again only when it really changes.

A refresh sends at most ``max_points`` rows (:func:`decimate`: every k-th row, the same rows from one
refresh to the next, and the newest): the plots are about 440 px wide, more points draw nothing more.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import viser
import viser.uplot as uplot

from groundstation.flight.snapshot import AppSnapshot
from web.glance import ground_speed_mps

# columns of the ring
T, D, D_STAR, D_TRUE, WX, W_STAR, WZ, THRUST, TILT, SPEED, V_STAR = range(11)
N_COLS = 11
MAX_POINTS = 400
"""rows per plot per refresh at most (:func:`decimate`)"""


@dataclass(frozen=True)
class PlotSpec:
    title: str
    columns: tuple[int, ...]
    labels: tuple[str, ...]
    colours: tuple[str, ...]


PLOTS = (
    PlotSpec(
        "d (m)", (D, D_STAR, D_TRUE), ("d", "d*", "d true"), ("#1971c2", "#e8590c", "#2f9e44")
    ),
    PlotSpec("speed (m/s)", (SPEED, V_STAR), ("ground speed", "v*"), ("#1971c2", "#e8590c")),
    PlotSpec("w_x (1/s)", (WX, W_STAR), ("w_x", "ω*"), ("#1971c2", "#e8590c")),
    PlotSpec("w_z (1/s)", (WZ,), ("w_z",), ("#1971c2",)),
    PlotSpec("thrust (N)", (THRUST,), ("thrust",), ("#7048e8",)),
    PlotSpec("tilt (°)", (TILT,), ("tilt",), ("#7048e8",)),
)


class History:
    """Ring buffer of plotted values, one row per snapshot time."""

    def __init__(self, capacity: int) -> None:
        self._buf = np.full((capacity, N_COLS), np.nan)
        self._n = 0
        self.t0: float | None = None
        self._last_t = -np.inf

    @property
    def n(self) -> int:
        return min(self._n, len(self._buf))

    def add(self, s: AppSnapshot) -> bool:
        """Append the snapshot's values; False when its time is not newer than the last row."""
        if s.t_s <= self._last_t:
            return False
        self._last_t = s.t_s
        if self.t0 is None:  # the plots' time axis: seconds since the flight application started
            self.t0 = s.started_at_s if s.started_at_s is not None else s.t_s
        row = np.full(N_COLS, np.nan)
        row[T] = s.t_s - self.t0
        row[D_STAR] = s.d_star_m
        row[W_STAR] = s.omega_star
        row[V_STAR] = s.v_star_mps
        v = ground_speed_mps(s)
        if v is not None:
            row[SPEED] = v
        e = s.estimate
        if e is not None and e.valid:
            row[D], row[WX], row[WZ] = e.d_m, e.w_x, e.w_z
        c = getattr(s.truth, "clearance_m", None) if s.truth is not None else None
        if c is not None:
            row[D_TRUE] = c
        if s.thrust_n is not None:
            row[THRUST] = s.thrust_n
        if s.tilt_deg is not None:
            row[TILT] = s.tilt_deg
        row[~np.isfinite(row)] = np.nan  # an infinity is not a value either
        self._buf[self._n % len(self._buf)] = row
        self._n += 1
        return True

    @property
    def count(self) -> int:
        """rows ever added (the absolute index of the next one)"""
        return self._n

    def window(self, span_s: float) -> np.ndarray:
        """(n, N_COLS) rows of the last ``span_s`` seconds, oldest first."""
        n, cap = self.n, len(self._buf)
        if self._n <= cap:
            rows = self._buf[:n]
        else:
            i = self._n % cap
            rows = np.concatenate([self._buf[i:], self._buf[:i]])
        if n == 0:
            return rows
        t_end = rows[-1, T]
        k = int(np.searchsorted(rows[:, T], t_end - span_s, side="left"))
        return rows[k:]


class LivePlots:
    """The uplot handles (shared by every tab) and their refresh."""

    def __init__(
        self, gui: viser.GuiApi, *, window_s: float, sample_rate_hz: float, show_truth: bool,
        max_points: int = MAX_POINTS,
    ) -> None:
        """``sample_rate_hz``: the most rows per second :meth:`add` will see (the poll rate)."""
        self.window_s = window_s
        self.max_points = max_points
        self.history = History(int(window_s * sample_rate_hz * 1.2) + 64)
        self.show_truth = show_truth
        self.handles: list[viser.GuiUplotHandle] = []
        self._cols: list[list[int]] = []
        self._ranges: list[tuple[float, float] | None] = []
        self.updates = 0
        empty = np.zeros(2)
        for spec in PLOTS:
            cols = [c for c in spec.columns if show_truth or c != D_TRUE]
            series: list[uplot.Series] = [uplot.Series(label="t (s)")]
            for c in cols:
                i = spec.columns.index(c)
                series.append(uplot.Series(label=spec.labels[i], stroke=spec.colours[i], width=2))
            h = gui.add_uplot(
                tuple(np.array([0.0, 1.0]) if j == 0 else empty for j in range(len(cols) + 1)),
                tuple(series),
                title=spec.title,
                height=140,
                scales={"x": uplot.Scale(time=False, auto=True)},
                legend=uplot.Legend(show=True, live=False),
                cursor=uplot.Cursor(show=False),
            )
            self.handles.append(h)
            self._cols.append(cols)
            self._ranges.append(None)

    def add(self, s: AppSnapshot) -> bool:
        return self.history.add(s)

    def refresh(self) -> None:
        rows = self.history.window(self.window_s)
        if len(rows) < 2:
            return
        rows = decimate(rows, self.history.count, self.max_points)
        x = np.ascontiguousarray(rows[:, T])
        for i, (h, cols) in enumerate(zip(self.handles, self._cols, strict=True)):
            ys = plot_columns(rows, cols)
            r = y_range(ys)
            if r is not None and r != self._ranges[i]:
                self._ranges[i] = r
                h.scales = {"x": uplot.Scale(time=False, auto=True),
                            "y": uplot.Scale(auto=False, range=r)}
            h.data = (x, *ys)
        self.updates += 1


def decimate(rows: np.ndarray, count: int, max_points: int) -> np.ndarray:
    """At most ``max_points`` of ``rows`` (the newest rows of a history of ``count`` rows ever
    added): those whose absolute index is a multiple of k (the smallest k that fits), so that the
    same samples stay in view as the window slides (no shimmer), plus the newest."""
    if max_points < 2:
        raise ValueError(f"max_points must be >= 2, got {max_points}")
    n = len(rows)
    if n <= max_points:
        return rows
    k = -(-n // (max_points - 1))
    first = count - n  # absolute index of rows[0]
    idx = np.arange((-first) % k, n, k)
    if idx[-1] != n - 1:
        idx = np.append(idx, n - 1)
    return rows[idx]


def y_range(ys: list[np.ndarray]) -> tuple[float, float] | None:
    """The y range of one plot: its finite values padded by 5 % (a constant one by 10 % of its
    size, at least 0.1), outward to a round step (a tenth of the span's decade, halved), so that
    values moving inside it do not change it. None when nothing in the window is finite."""
    vals = np.concatenate([y[np.isfinite(y)] for y in ys]) if ys else np.zeros(0)
    if not len(vals):
        return None
    lo, hi = float(vals.min()), float(vals.max())
    span = hi - lo
    pad = 0.05 * span if span > 0.0 else max(0.1 * abs(hi), 0.1)
    lo, hi = lo - pad, hi + pad
    step = 10.0 ** np.floor(np.log10(hi - lo)) / 2.0
    return (float(np.floor(lo / step) * step), float(np.ceil(hi / step) * step))


def plot_columns(rows: np.ndarray, cols: list[int]) -> list[np.ndarray]:
    """The y columns of one plot. A column with no finite value in the window makes uplot's
    auto-range NaN and blanks the whole plot (the set-point and the truth with it: measured in
    chromium, viser 1.1.1): such a column gets one sample, a copy of another column's value at
    the same time, which is drawn on top of that one (one sample draws no line)."""
    out = [np.ascontiguousarray(rows[:, c]) for c in cols]
    finite = [np.isfinite(y) for y in out]
    for i, y in enumerate(out):
        if finite[i].any():
            continue
        for j, other in enumerate(out):
            if j != i and finite[j].any():
                k = int(np.argmax(finite[j]))
                y = y.copy()
                y[k] = other[k]
                out[i] = y
                break
    return out
