"""The outcome map of a campaign: every run over two columns, coloured by its outcome, with the
steady error of the settled runs beside it, and region (23) and the bounds (28) drawn over it when
the axes are kD/kP and the slope."""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from groundstation.campaign.outcome import Outcome, bounds_28, region_at

COLOURS = {
    Outcome.COMPLETED.value: "#2ca02c",
    Outcome.OSCILLATING.value: "#ff7f0e",
    Outcome.FAILSAFE.value: "#9467bd",
    Outcome.COLLISION.value: "#d62728",
    Outcome.ERROR.value: "#7f7f7f",
}
RATIO_COLUMNS = ("kd_over_kp", "control.kd/control.kp")
SLOPE_COLUMNS = ("slope_deg",)
LABELS = {"kd_over_kp": "kD/kP", "control.kd/control.kp": "kD/kP", "slope_deg": "terrain slope (deg)",
          "video_latency_s": "video latency (s)", "imu_rate_hz": "IMU rate (Hz)"}


def _spread(rows: Sequence[Mapping[str, Any]], x: str, y: str, log_x: bool) -> list[tuple[float, float]]:
    """Each run's plotting position: runs sharing a point (the seeds) side by side along x."""
    groups: dict[tuple[float, float], list[int]] = defaultdict(list)
    for i, r in enumerate(rows):
        groups[(float(r[x]), float(r[y]))].append(i)
    xs = sorted({float(r[x]) for r in rows})
    if log_x and len(xs) > 1 and xs[0] > 0:
        step = min(math.log(b / a) for a, b in zip(xs, xs[1:], strict=False))
    elif len(xs) > 1:
        step = min(b - a for a, b in zip(xs, xs[1:], strict=False))
    else:
        step = 1.0
    pos: list[tuple[float, float]] = [(0.0, 0.0)] * len(rows)
    for (gx, gy), idx in groups.items():
        n = len(idx)
        for k, i in enumerate(idx):
            off = (k - (n - 1) / 2) * 0.5 * step / max(n, 1)
            pos[i] = (gx * math.exp(off) if log_x else gx + off, gy)
    return pos


def _theory(ax: Any, rows: Sequence[Mapping[str, Any]], y_lo: float, y_hi: float) -> None:
    theta0 = float(rows[0]["theta0_deg"])
    alpha = np.linspace(max(y_lo, 0.05), max(y_hi, 0.1), 200)
    lower = [region_at(theta0, a).lower for a in alpha]
    upper = [region_at(theta0, a).upper for a in alpha]
    ax.plot(lower, alpha, "k-", lw=1.5, label="region (23) boundary")
    ax.plot(upper, alpha, "k-", lw=1.5)
    b = bounds_28(theta0, float(rows[0]["slope_uncertainty_deg"]))
    unc = float(rows[0]["slope_uncertainty_deg"])
    for v in (b.lower, b.upper):
        ax.axvline(v, color="k", ls="--", lw=1.0)
    ax.plot([], [], "k--", lw=1.0, label=f"bounds (28) for α̃ = {unc:g}°: "
            f"{b.lower:.4f} < kD/kP < {b.upper:.2f}")


def outcome_map(rows: Sequence[Mapping[str, Any]], out: Path, *, x: str = "kd_over_kp", y: str = "slope_deg",
                title: str = "") -> Path:
    """Write the PNG of the map of ``rows`` over columns ``x`` and ``y``; returns its path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [r for r in rows if r.get(x) is not None and r.get(y) is not None]
    if not rows:
        raise ValueError(f"no row has both {x!r} and {y!r}")
    xs = [float(r[x]) for r in rows]
    log_x = min(xs) > 0 and (x in RATIO_COLUMNS or max(xs) / min(xs) > 20)
    pos = _spread(rows, x, y, log_x)
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(13, 5.5), sharey=True)
    for outcome, colour in COLOURS.items():
        pts = [p for p, r in zip(pos, rows, strict=True) if r["outcome"] == outcome]
        if pts:
            ax.scatter([p[0] for p in pts], [p[1] for p in pts], c=colour, s=36, edgecolors="k",
                       linewidths=0.4, label=f"{outcome} ({len(pts)})", zorder=3)
    settled = [(p, r) for p, r in zip(pos, rows, strict=True)
               if r["outcome"] == Outcome.COMPLETED.value and r.get("d_final_rel_error") is not None]
    if settled:
        err = [100.0 * abs(float(r["d_final_rel_error"])) for _, r in settled]
        sc = ax2.scatter([p[0] for p, _ in settled], [p[1] for p, _ in settled], c=err, cmap="viridis",
                         s=36, edgecolors="k", linewidths=0.4, zorder=3)
        fig.colorbar(sc, ax=ax2, label="|steady error| vs A d* (%)")
    unsettled = [p for p, r in zip(pos, rows, strict=True) if r["outcome"] != Outcome.COMPLETED.value]
    if unsettled:
        ax2.scatter([p[0] for p in unsettled], [p[1] for p in unsettled], marker="x", c="#999999", s=20,
                    label="not settled", zorder=2)
    ys = [float(r[y]) for r in rows]
    if x in RATIO_COLUMNS and y in SLOPE_COLUMNS:
        for a in (ax, ax2):
            _theory(a, rows, min(ys), max(ys))
    for a in (ax, ax2):
        if log_x:
            a.set_xscale("log")
        if log_x:
            a.set_xlim(min(xs) / 1.6, max(xs) * 1.6)
        else:
            pad = 0.05 * (max(xs) - min(xs)) or 1.0
            a.set_xlim(min(xs) - pad, max(xs) + pad)
        a.set_xlabel(LABELS.get(x, x))
        a.grid(True, alpha=0.3)
    ax.set_ylabel(LABELS.get(y, y))
    ax.set_title("outcome of each run")
    ax2.set_title("steady error of the settled runs")
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=3)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
