"""Failsafe reaction times in the real-time simulator: fault injected → first failsafe command on the wire.

    .venv/bin/python benchmarks/bench_reaction.py [--reps 20] [--kinds video,telemetry,silent]

Targets (issue 12 §5): video and telemetry faults ≤ 0.3 s p99 beyond their configured thresholds
(``failsafe.video_stale_s``, ``failsafe.telemetry_stale_s``); link loss ≤ ``failsafe.link_lost_s`` + 0.1 s.

The simulator runs in its own process in real time (MAVLink over UDP, the video as MJPEG over HTTP),
the ground station's flight loop on its threads, as in a real flight. While FOLLOWING (the flat
scenario, d* = 1 m), the benchmark asks the simulator process for a fault from now over its stdin
(``SimVehicle.inject_fault``); the simulator answers with the monotonic time of the tick the fault
starts at (CLOCK_MONOTONIC, the ground station's clock). The outgoing MAVLink messages are decoded
from the link with the ground time of their write (``drivers.mavlink.wiretap``). Per fault:

- ``video``: a 0.6 s cut (no frame captured in it is delivered): → the first attitude target of the
  HOLD (level, hover thrust) written after the failsafe; ``hold_s`` = 2 s here so that the follow
  resumes and the next cut comes in the same flight. The cut starts at a capture: the last frame
  before it arrived about one frame period plus the video latency before the fault's reference.
- ``telemetry``: the attitude/IMU streams stop, the heartbeat goes on: → the COMMAND_LONG
  DO_SET_MODE LAND (the fallback mode). One flight per repetition (the flight ends landing).
- ``silent``: the radio is out both ways: → the link-loss failsafe (its reaction is to send nothing
  more: the figure is the detection, and no attitude target may follow it); the LAND of the stale
  telemetry before it is printed too. One flight per repetition.

Printed per kind: n, median / p99 / max of fault → wire, the p99's margin beyond the threshold, and
PASS/FAIL against the target; the detection (fault → the supervisor's failsafe event) beside it.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from drivers.mavlink.wiretap import WireTap  # noqa: E402
from groundstation.cli.session import close_run, start_sim_flight  # noqa: E402
from groundstation.config import Config, load_scenario  # noqa: E402
from groundstation.core.safety import FailsafeKind  # noqa: E402
from groundstation.core.types import FlightMode  # noqa: E402
from groundstation.flight.fsm import FlightState  # noqa: E402
from groundstation.flight.loop import FlightApp  # noqa: E402
from groundstation.flight.plan import Plan, PlanStep  # noqa: E402

KINDS = {
    "video": (FailsafeKind.VIDEO_STALE, FailsafeKind.FLOW_QUALITY),
    "telemetry": (FailsafeKind.TELEMETRY_STALE,),
    "silent": (FailsafeKind.LINK_LOST,),
}
DURATION_S = {"video": 0.6, "telemetry": 3.0, "silent": 3.0}
FOLLOW_BEFORE_FAULT_S = 1.5


@dataclass
class Rep:
    t_fault: float
    detect_s: float | None = None
    wire_s: float | None = None
    extra_s: float | None = None
    """silent: the stale telemetry's LAND before the link-loss failsafe"""
    targets_after: int = 0
    note: str = ""


@dataclass
class Collector:
    kind: str
    want: int
    reps: list[Rep] = field(default_factory=list)
    pending: tuple[Rep, int] | None = None
    flight_done: bool = False

    def on_tick(self, app: FlightApp, sim: object, tap: WireTap, final: bool = False) -> None:
        """``final``: the flight has ended; settle the pending repetition with what was seen."""
        tap.drain()
        now = app.clock.now()
        if self.pending is None:
            if self.flight_done or len(self.reps) >= self.want:
                return
            if app.fsm.state is FlightState.FOLLOWING and app.fsm.time_in_state(now) >= FOLLOW_BEFORE_FAULT_S:
                if self.kind == "video" and not tap.targets(now - 0.2):
                    return  # following, and commanding
                t_fault = sim.inject_fault(self.kind, DURATION_S[self.kind])  # type: ignore[attr-defined]
                self.pending = (Rep(t_fault), len(app.supervisor.failsafes))
            return
        rep, n0 = self.pending
        fs = next((f for f in app.supervisor.failsafes[n0:] if f.kind in KINDS[self.kind] and not f.alarm),
                  None)
        if fs is None:
            if now - rep.t_fault > 10.0:
                rep.note = "no failsafe within 10 s"
                self._done(rep)
            return
        rep.detect_s = fs.t_s - rep.t_fault
        if self.kind == "video":
            first = next(iter(tap.targets(fs.t_s)), None)
            if first is None:
                return
            rep.wire_s = first.t_s - rep.t_fault
        elif self.kind == "telemetry":
            land = tap.first_mode_request(FlightMode.LAND, rep.t_fault)
            if land is None:
                return
            rep.wire_s = land.t_s - rep.t_fault
        else:
            if now < fs.t_s + 0.5 and not final:  # watch that nothing more is commanded
                return
            rep.wire_s = rep.detect_s
            land = tap.first_mode_request(FlightMode.LAND, rep.t_fault)
            rep.extra_s = None if land is None else land.t_s - rep.t_fault
            rep.targets_after = len(tap.targets(fs.t_s + 1e-9))
        self._done(rep)

    def _done(self, rep: Rep) -> None:
        self.reps.append(rep)
        self.pending = None
        if self.kind != "video":
            self.flight_done = True


#: the thresholds of the faults not measured, raised (``--tolerant``) so that a stall of the machine
#: (the simulator or the loop starved for 0.5-2 s on a loaded 2-core machine) does not end the flight
#: before the fault; the measured fault keeps its default threshold
TOLERANT = {
    "video": ["failsafe.telemetry_stale_s=2.0", "failsafe.link_lost_s=5.0"],
    "telemetry": ["failsafe.link_lost_s=5.0"],
    "silent": ["failsafe.telemetry_stale_s=3.0"],
}


def config_for(kind: str, tolerant: bool = False) -> Config:
    over = ["sim.camera.dropouts=[]", "flight.settle_s=0.5", "flight.follow_time_s=600",
            "failsafe.hold_s=2.0"]  # a video HOLD (the cut, or a stall) ends back in the follow
    if tolerant:
        over += TOLERANT[kind]
    return load_scenario("flat", over)


def run_kind(kind: str, n: int, max_flights: int, budget_s: float,
             tolerant: bool) -> tuple[Config, list[Rep]]:
    col = Collector(kind, n)
    cfg = config_for(kind, tolerant)
    flights = 0
    t_end = time.monotonic() + budget_s
    while len(col.reps) < n and flights < max_flights and time.monotonic() < t_end:
        flights += 1
        col.flight_done = False
        n_before = len(col.reps)
        run, sim = start_sim_flight(cfg, lockstep=False)
        tap = WireTap(run.app.link)
        plan = run.plan
        assert plan is not None
        plan.ride_out_failsafes = True  # the follow resumes after a HOLD (each cut, a stall)

        def on_tick(app: FlightApp, sim: object = sim, tap: WireTap = tap, plan: Plan = plan) -> None:
            col.on_tick(app, sim, tap)
            if (col.flight_done or len(col.reps) >= n) and col.pending is None:
                plan.step_name = PlanStep.DONE

        run.on_tick = on_tick
        try:
            run.run_realtime(min(120.0 if kind != "video" else 60.0 + 6.0 * n,
                                 max(t_end - time.monotonic(), 30.0)))
        finally:
            close_run(run, sim)
        if col.pending is not None:
            col.on_tick(run.app, sim, tap, final=True)
        if col.pending is not None:
            col.pending[0].note = "flight ended before the reaction"
            col.reps.append(col.pending[0])
            col.pending = None
        app = run.app
        for r in col.reps[n_before:]:
            print(f"    fault -> wire {r.wire_s}, -> failsafe {r.detect_s} {r.note}", flush=True)
        why = "; ".join(f"{f.kind.value}" for f in app.supervisor.failsafes[:4])
        print(f"  {kind}: flight {flights}, {len(col.reps)}/{n} repetitions; "
              f"{' '.join(tr.new.value for tr in app.fsm.transitions[3:])}; failsafes: {why}", flush=True)
    return cfg, col.reps


def pct(x: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(x), q)) if x else float("nan")


def report(kind: str, cfg: Config, reps: list[Rep]) -> bool:
    f = cfg.failsafe
    threshold = {"video": f.video_stale_s, "telemetry": f.telemetry_stale_s, "silent": f.link_lost_s}[kind]
    wire = [r.wire_s for r in reps if r.wire_s is not None]
    det = [r.detect_s for r in reps if r.detect_s is not None]
    missed = [r.note for r in reps if r.wire_s is None]
    if kind == "silent":
        ok = bool(wire) and not missed and max(wire) <= f.link_lost_s + 0.1
        ok = ok and all(r.targets_after == 0 for r in reps)
        target = f"max <= link_lost_s + 0.1 = {f.link_lost_s + 0.1:.2f} s, no target after"
    else:
        ok = bool(wire) and not missed and pct(wire, 99) - threshold <= 0.3
        target = f"p99 <= threshold {threshold:.2f} + 0.30 s"
    print(f"\n{kind}: n = {len(wire)} (missed {len(missed)}{': ' + '; '.join(missed) if missed else ''})")
    print(f"  fault -> wire    median {pct(wire, 50):.3f} s  p99 {pct(wire, 99):.3f} s  max "
          f"{max(wire) if wire else float('nan'):.3f} s;  p99 beyond the threshold ({threshold:.2f} s): "
          f"{pct(wire, 99) - threshold:+.3f} s")
    print(f"  fault -> failsafe event  median {pct(det, 50):.3f} s  p99 {pct(det, 99):.3f} s")
    if kind == "silent":
        extra = [r.extra_s for r in reps if r.extra_s is not None]
        if extra:
            print(f"  fault -> LAND (stale telemetry first)  median {pct(extra, 50):.3f} s  p99 "
                  f"{pct(extra, 99):.3f} s")
        n_after = sum(r.targets_after for r in reps)
        print(f"  attitude targets written after the link-loss failsafe: {n_after}")
    print(f"  target {target}: {'PASS' if ok else 'FAIL'}")
    return ok


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--reps", type=int, default=20, help="repetitions per kind")
    ap.add_argument("--kinds", default="video,telemetry,silent")
    ap.add_argument("--max-flights", type=int, default=40, help="per kind")
    ap.add_argument("--tolerant", action="store_true",
                    help="raise the thresholds of the faults not measured (TOLERANT): a loaded machine")
    ap.add_argument("--budget-s", type=float, default=200.0, help="per kind (flights started before it ends)")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.ERROR)
    t0 = time.monotonic()
    print(f"load average at the start: {' '.join(f'{x:.1f}' for x in os.getloadavg())} "
          f"({os.cpu_count()} cores){'; tolerant thresholds' if args.tolerant else ''}", flush=True)
    results = {}
    for kind in args.kinds.split(","):
        if kind not in KINDS:
            ap.error(f"unknown kind {kind}; one of {', '.join(KINDS)}")
        results[kind] = run_kind(kind, args.reps, args.max_flights, args.budget_s, args.tolerant)
    ok = all([report(k, cfg, reps) for k, (cfg, reps) in results.items()])
    print(f"load average at the end: {' '.join(f'{x:.1f}' for x in os.getloadavg())}")
    print(f"\ntotal {time.monotonic() - t0:.0f} s")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
