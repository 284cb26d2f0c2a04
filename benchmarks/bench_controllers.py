"""Law (11) against two baselines on the same scenarios and seeds (issue 6 benchmark), plus the
flight loop's time per frame at 320×240 and 640×480.

    .venv/bin/python benchmarks/bench_controllers.py [--quick] [--seeds 1 2]

Controllers (groundstation/core/baselines.py), all on the same velocity loops, limits, estimator and
flights (lockstep, seeded):
- herisse: law (11);
- linear_flow: PI on the forward flow with a lead (Ruffier and Franceschini style);
- rangefinder: PD on the TRUE clearance (an ideal rangefinder: no noise, no latency).

Columns: RMS clearance error after the first 10 s of following, against each controller's own
expected equilibrium (d*, or for R̂t = I3 on a ramp A d* for (11) and the integral's (cos α̃ + λ sin α̃
tan α̃) d* for the linear regulator); the minimum clearance while following; the settling time (last
exit from ±10 % of the equilibrium). The simulator's velocity sensor has a slowly varying bias
(0.02 m/s std) like GPS: a flow controller regulates d = v/ω* through it, the rangefinder does not;
``--ideal-velocity`` removes it to separate the two effects.

The velocity-bias rows (issue 13 §3; ``--bias-only [SCENARIO ...]`` runs just them) fly (11) with the
bias present and the de-biasing from the position (``estimator.velocity_bias``) on and off:
``scale`` = the velocity reads 5 % slow (ArduPilot's EKF, measured) with no Gauss-Markov part,
``gm`` = the simulator's default 0.02 m/s Gauss-Markov bias. Steady error = mean over the last 10 s
of following of (d - ref) / ref, ref = A d* (R̂t = I3 on the ramp) or d*.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from groundstation.cli.session import close_run, fly_sim
from groundstation.config import load_scenario
from groundstation.config.sections import SlopeMode
from groundstation.core.theory import equilibrium_factor_A
from groundstation.core.window import window_lambda
from groundstation.logs.report import settle_and_rms, signed_tilt_rad

LAWS = ("herisse", "linear_flow", "rangefinder")


def expected_d(law: str, cfg, tilt: float) -> float:
    c = cfg.control
    d_star = c.v_star_mps / c.omega_star
    th = np.radians(cfg.window.theta0_deg)
    if law == "rangefinder" or abs(tilt) < 1e-9:
        return d_star
    if law == "herisse":
        return d_star * equilibrium_factor_A(th, tilt, c.kp, c.kd)
    lam = window_lambda(th)
    return d_star * (np.cos(tilt) + lam * np.sin(tilt) * np.tan(tilt))


def fly(scenario: str, law: str, seed: int, extra: list[str]) -> dict:
    cfg = load_scenario(scenario, [f"control.law={law}", f"sim.seed={seed}", *extra])
    t0 = time.perf_counter()
    rep, run, sim = fly_sim(cfg, lockstep=True)
    wall = time.perf_counter() - t0
    try:
        spans = run.following_spans()
        pts = sim.truth_points()
        course = np.array(
            [np.cos(np.radians(cfg.control.course_deg)), np.sin(np.radians(cfg.control.course_deg)), 0.0]
        )
        identity = cfg.control.slope_mode is SlopeMode.IDENTITY
        rows = []
        for p in pts:
            if any(a + 10.0 <= p.t_s <= b for a, b in spans):
                n = np.array(p.normal_ned)
                tilt = (
                    signed_tilt_rad(np.array([0.0, 0.0, 1.0]), n, course)
                    if identity and law != "rangefinder"
                    else 0.0
                )
                rows.append((p.t_s, p.clearance_m, expected_d(law, cfg, tilt)))
        follow = [p.clearance_m for p in pts if any(a <= p.t_s <= b for a, b in spans)]
        out = {
            "scenario": scenario,
            "law": law,
            "seed": seed,
            "exit": rep["exit_reason"],
            "collided": rep["collided"],
            "wall_s": wall,
            "loop_p50": rep["loop_ms_p50"],
            "loop_p99": rep["loop_ms_p99"],
        }
        if rows:
            t, d, ref = (np.array(x) for x in zip(*rows, strict=True))
            out["rms"] = float(np.sqrt(np.mean((d - ref) ** 2)))
            settle, _ = settle_and_rms(t, d, ref)
            out["settle"] = None if settle is None else settle + 10.0
            last = t >= t[-1] - 10.0
            out["steady"] = float(np.mean(d[last] - ref[last]) / np.mean(ref[last]))
        out["min_d"] = float(min(follow)) if follow else None
        return out
    finally:
        close_run(run, sim)


def fmt(v, f=".3f") -> str:
    return "-" if v is None else format(v, f)


def loop_times(quick: bool) -> None:
    print("\nflight loop time per frame (lockstep, paper-experiment, this machine, one process)")
    print(f"{'image':>9} {'p50 ms':>8} {'p99 ms':>8}")
    for w, h in ((320, 240), (640, 480)):
        cfg = load_scenario(
            "paper-experiment",
            [
                f"camera.width_px={w}",
                f"camera.height_px={h}",
                "flight.follow_time_s=" + ("10" if quick else "30"),
            ],
        )
        rep, run, sim = fly_sim(cfg, lockstep=True)
        close_run(run, sim)
        print(f"{w}x{h:<5} {rep['loop_ms_p50']:8.2f} {rep['loop_ms_p99']:8.2f}")


_NOT_FLOWN: dict = {"exit": "-", "collided": False}
"""an arm left out (``--bias-arms``)"""

BIAS = {
    "scale": ["sim.sensors.velocity_scale_error=-0.05", "sim.sensors.velocity_bias_mps=0.0"],
    "gm": [],
}
"""the velocity bias of the bias rows: ArduPilot's measured 5 % scale error (slow), or the
simulator's default 0.02 m/s Gauss-Markov bias (30 s)"""


ARMS = ("on", "off", "rf")
"""the flights of a bias row: (11) de-biased, (11) as measured, the ideal rangefinder"""


def bias_rows(scenarios: list[str], seeds: list[int], kinds: list[str],
              arms: tuple[str, ...] = ARMS) -> None:
    """(11) with the velocity bias present, de-biasing on and off, against the ideal rangefinder
    (issue 13 §3): RMS and steady error (mean of the last 10 s of following against A d* or d*)."""
    print("\nvelocity bias present: (11) with the velocity de-biased from the position (on) or not "
          "(off); rangefinder = ideal")
    print(f"{'scenario':<17}{'bias':<6}{'seed':>5} {'RMS on':>8}{'RMS off':>9}{'RMS rf':>8}"
          f"{'on/rf':>7}{'steady on':>11}{'steady off':>11}{'steady rf':>10}  exits")
    worst: dict[tuple[str, str, str], tuple[float, int]] = {}
    for sc in scenarios:
        for seed in seeds:
            # d of the rangefinder does not depend on the velocity's bias
            rf = fly(sc, "rangefinder", seed, []) if "rf" in arms else _NOT_FLOWN
            for kind in kinds:
                extra = BIAS[kind]
                on = (fly(sc, "herisse", seed, [*extra, "estimator.velocity_bias=true"])
                      if "on" in arms else _NOT_FLOWN)
                off = (fly(sc, "herisse", seed, [*extra, "estimator.velocity_bias=false"])
                       if "off" in arms else _NOT_FLOWN)
                ratio = on["rms"] / rf["rms"] if on.get("rms") and rf.get("rms") else None
                for name, r in (("on", on), ("off", off), ("rf", rf)):
                    st = r.get("steady")
                    w = worst.get((sc, kind, name), (0.0, 0))
                    if st is not None and abs(st) >= abs(w[0]):
                        worst[(sc, kind, name)] = (st, seed)
                exits = "/".join(r["exit"] + (" COLL" if r["collided"] else "") for r in (on, off, rf))
                print(f"{sc:<17}{kind:<6}{seed:>5} {fmt(on.get('rms')):>8}{fmt(off.get('rms')):>9}"
                      f"{fmt(rf.get('rms')):>8}{fmt(ratio, '.2f'):>7}"
                      f"{fmt(on.get('steady'), '+.2%'):>11}{fmt(off.get('steady'), '+.2%'):>11}"
                      f"{fmt(rf.get('steady'), '+.2%'):>10}  {exits}", flush=True)
    for sc in scenarios:
        for kind in kinds:
            print(f"{sc:<17}{kind:<6} worst |steady| over seeds {seeds}: " + ", ".join(
                f"{n} {v:+.2%} (seed {sd})" for (a, k, n), (v, sd) in worst.items()
                if a == sc and k == kind), flush=True)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="fewer scenarios, shorter follows")
    ap.add_argument("--seeds", type=int, nargs="+", default=[1])
    ap.add_argument("--ideal-velocity", action="store_true", help="no velocity-sensor bias")
    ap.add_argument("--bias-only", nargs="*", metavar="SCENARIO",
                    help="only the velocity-bias rows (default scenarios: paper-sim, paper-experiment)")
    ap.add_argument("--bias", nargs="+", choices=sorted(BIAS), default=["scale", "gm"])
    ap.add_argument("--bias-arms", nargs="+", choices=ARMS, default=list(ARMS),
                    help="which flights of a bias row to fly (default all)")
    args = ap.parse_args()
    if args.bias_only is not None:
        bias_rows(args.bias_only or ["paper-sim", "paper-experiment"], args.seeds, args.bias,
                  tuple(args.bias_arms))
        return
    scenarios = ["flat", "step"] if args.quick else ["flat", "step", "wind", "paper-experiment", "paper-sim"]
    extra = ["flight.follow_time_s=30"] if args.quick else []
    if args.ideal_velocity:
        extra.append("sim.sensors.velocity_bias_mps=0.0")
    results = [fly(sc, law, seed, extra) for sc in scenarios for seed in args.seeds for law in LAWS]
    print(
        f"{'scenario':<17}{'seed':>5} {'law':<12}{'exit':<11}{'RMS m':>8}{'min d m':>9}"
        f"{'settle s':>10}{'RMS/rangef.':>13}{'RMS/linear':>12}"
    )
    for sc in scenarios:
        for seed in args.seeds:
            by = {r["law"]: r for r in results if r["scenario"] == sc and r["seed"] == seed}
            for law in LAWS:
                r = by[law]
                ratio_rf = ratio_lin = None
                if law == "herisse" and r.get("rms") is not None:
                    if by["rangefinder"].get("rms"):
                        ratio_rf = r["rms"] / by["rangefinder"]["rms"]
                    if by["linear_flow"].get("rms"):
                        ratio_lin = r["rms"] / by["linear_flow"]["rms"]
                exit_ = r["exit"] + (" COLL" if r["collided"] else "")
                print(
                    f"{sc:<17}{seed:>5} {law:<12}{exit_:<11}{fmt(r.get('rms')):>8}"
                    f"{fmt(r.get('min_d')):>9}{fmt(r.get('settle'), '.1f'):>10}"
                    f"{fmt(ratio_rf, '.2f'):>13}{fmt(ratio_lin, '.2f'):>12}"
                )
    herisse = [r for r in results if r["law"] == "herisse" and r.get("rms") is not None]
    rf = {(r["scenario"], r["seed"]): r for r in results if r["law"] == "rangefinder"}
    lin = {(r["scenario"], r["seed"]): r for r in results if r["law"] == "linear_flow"}
    q_rf = [
        r["rms"] / rf[(r["scenario"], r["seed"])]["rms"]
        for r in herisse
        if rf[(r["scenario"], r["seed"])].get("rms")
    ]
    q_lin = [
        r["rms"] / lin[(r["scenario"], r["seed"])]["rms"]
        for r in herisse
        if lin[(r["scenario"], r["seed"])].get("rms")
    ]
    print(
        f"\nmedian RMS ratio (11)/rangefinder: {np.median(q_rf):.2f} (target <= 1.2); "
        f"(11)/linear: {np.median(q_lin):.2f} (target <= 0.5)"
    )
    bias_rows(["paper-sim", "paper-experiment"], args.seeds, args.bias)
    loop_times(args.quick)


if __name__ == "__main__":
    main()
