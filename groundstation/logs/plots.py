"""PNG figures of a flight log in the style of the paper's Fig. 3, 4 and 6."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from groundstation.logs.recorder import read_signals  # noqa: E402


def _series(records: list[dict[str, Any]], kind: str, *keys: str) -> tuple[np.ndarray, ...]:
    rows = [r for r in records if r["type"] == kind and all(k in r and r[k] is not None for k in keys)]
    t = np.array([r["t"] for r in rows])
    return (t, *[np.array([r[k] for r in rows], dtype=float) for k in keys])


def _following_spans(records: list[dict[str, Any]]) -> list[tuple[float, float]]:
    spans, start = [], None
    for r in records:
        if r["type"] == "transition":
            if r["new"] == "FOLLOWING" and start is None:
                start = r["t"]
            elif r["old"] == "FOLLOWING" and start is not None:
                spans.append((start, r["t"]))
                start = None
    if start is not None and records:
        spans.append((start, records[-1]["t"]))
    return spans


def _shade(ax: Any, spans: list[tuple[float, float]], t0: float) -> None:
    for a, b in spans:
        ax.axvspan(a - t0, b - t0, color="0.92", zorder=0)


def _save(fig: Any, path: Path, written: list[Path]) -> None:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    written.append(path)


def _time_axes(fig: Any, axes: Any, ylabels: tuple[str, ...], xlabel: str, title: str,
               spans: list[tuple[float, float]], t0: float, path: Path, written: list[Path]) -> None:
    """Shade the following spans, label, grid and save a column of time plots."""
    for ax, lab in zip(axes, ylabels, strict=True):
        _shade(ax, spans, t0)
        ax.set_ylabel(lab)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right")
    axes[-1].set_xlabel(xlabel)
    axes[0].set_title(title)
    _save(fig, path, written)


def write_plots(folder: str | Path, out_dir: str | Path) -> list[Path]:
    """Write trajectory.png (Fig. 3), distance_flow.png (Fig. 4), speed_flow.png (Fig. 6)."""
    folder, out = Path(folder), Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    recs = read_signals(folder)
    if not recs:
        raise ValueError(f"{folder}: no signals recorded")
    t0 = recs[0]["t"]
    spans = _following_spans(recs)
    written: list[Path] = []

    # Fig. 3: trajectory over the terrain (simulator truth when there is one)
    truth = [r for r in recs if r["type"] == "truth" and "p_ned" in r]
    fig, ax = plt.subplots(figsize=(8, 3.5))
    if truth:
        p = np.array([r["p_ned"] for r in truth])
        d = np.array([r["clearance_m"] for r in truth])
        n = np.array([r["normal_ned"] for r in truth])
        ground = p + d[:, None] * n
        ax.plot(ground[:, 0], -ground[:, 2], "r--", label="terrain")
        ax.plot(p[:, 0], -p[:, 2], "b-", label="vehicle")
        ax.set_xlabel("x (m, north)")
    else:
        t, d = _series(recs, "estimate", "d_m")
        ax.plot(t - t0, d, "b-", label="estimated d")
        ax.set_xlabel("t (s)")
    ax.set_ylabel("height (m)")
    ax.set_title("trajectory (cf. paper Fig. 3)")
    ax.legend()
    ax.grid(True, alpha=0.3)
    ax.set_aspect("equal" if truth else "auto")
    _save(fig, out / "trajectory.png", written)

    # Fig. 4: distance and flows
    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    t_e, d_e = _series(recs, "estimate", "d_m")
    if truth:
        t_t = np.array([r["t"] for r in truth])
        axes[0].plot(t_t - t0, [r["clearance_m"] for r in truth], "k-", lw=1, label="d (truth)")
    axes[0].plot(t_e - t0, d_e, "b-", lw=1, label="d (estimate)")
    ticks = [r for r in recs if r["type"] == "tick"]
    if ticks:
        tt = np.array([r["t"] for r in ticks]) - t0
        axes[0].plot(tt, [r["v_star_mps"] / r["omega_star"] for r in ticks], "r:", label="d*")
        axes[1].plot(tt, [r["omega_star"] for r in ticks], "r:", label="ω*")
    w = [(r["t"], r["w_t"]) for r in recs if r["type"] == "estimate" and r.get("w_t") is not None]
    if w:
        tw = np.array([a for a, _ in w]) - t0
        wt = np.array([b for _, b in w])
        axes[1].plot(tw, wt[:, 0], "b-", lw=1, label="w_x")
        axes[2].plot(tw, wt[:, 2], "b-", lw=1, label="w_z")
    _time_axes(fig, axes, ("d (m)", "w_x (1/s)", "w_z (1/s)"), "t (s); shaded: terrain following",
               "distance and translational flow (cf. paper Fig. 4)", spans, t0,
               out / "distance_flow.png", written)

    # Fig. 6: forward speed and forward flow
    fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    vel = [r for r in recs if r["type"] == "sample" and r["sample"]["stype"] == "velocity"]
    if vel:
        tv = np.array([r["t"] for r in vel]) - t0
        v = np.array([r["sample"]["v_ned"] for r in vel])
        axes[0].plot(tv, np.hypot(v[:, 0], v[:, 1]), "b-", lw=1, label="|v_xy|")
    if ticks:
        axes[0].plot(tt, [r["v_star_mps"] for r in ticks], "r:", label="v*")
        axes[1].plot(tt, [r["omega_star"] for r in ticks], "r:", label="ω*")
    if w:
        axes[1].plot(tw, wt[:, 0], "b-", lw=1, label="w_x")
    _time_axes(fig, axes, ("forward speed (m/s)", "w_x (1/s)"), "t (s)",
               "forward speed and forward flow (cf. paper Fig. 6)", spans, t0,
               out / "speed_flow.png", written)
    return written
