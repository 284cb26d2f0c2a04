"""Fault-injection campaign (issue 12 §8): what the ground station survives.

Each case is a short real-time flight on the built-in simulator (its own process) over loopback,
take-off, ~10 s of following, landing, with one fault injected through the UDP fault proxy
(drivers/faults/udp.py, its own process), the MJPEG relay (drivers/faults/video.py) or the
simulator's scripted camera faults; then 20 runs of ``groundstation sim`` killed with SIGKILL at
random times, each log read back. Prints one table: fault | crash? | failsafe action | reaction
time | records lost | outcome. Every attitude target the ground station sends is decoded in the
proxy and checked against the output gate's promise (finite unit quaternion, tilt within
control.tilt_max_deg, throttle in [0, 1]). One run per case (reaction times are single figures;
the kill -9 row gives the worst and the median gap).

    python benchmarks/bench_faults.py            # the full campaign, 10^5 mutated frames (~20 min)
    python benchmarks/bench_faults.py --quick    # a subset, shorter flights (~5 min)
    python benchmarks/bench_faults.py --only "loss 20 %" --only "spoofed heartbeat"
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from drivers.faults.udp import ProxySpec  # noqa: E402
from groundstation.cli.sim import raise_priority  # noqa: E402
from tests.faults.campaign import FAULT_AT_S, Case, Outcome, run_flight  # noqa: E402
from tests.faults.logfaults import kill9_campaign, run_disk_full  # noqa: E402


def cases(mutations: int, flight_s: float) -> list[Case]:
    return [
        Case("none (reference)"),
        # all of them within the flight: at the rate of a flight 30 % shorter than its estimate
        # (at mutations / flight_s, 80-86 % were injected before a flight on a quiet machine ended)
        Case(f"{mutations} mutated frames", ProxySpec(mutations=mutations,
                                                      mutation_rate_hz=mutations / (0.7 * flight_s)),
             start="connected"),
        Case("loss 5 %", ProxySpec(loss=0.05)),
        Case("loss 20 %", ProxySpec(loss=0.20)),
        Case("loss 50 %", ProxySpec(loss=0.50), must_complete=False),
        Case("duplication 20 %", ProxySpec(duplicate=0.20)),
        Case("reordering 20 %", ProxySpec(reorder=0.20)),
        Case("200 ms bursts every 1 s", ProxySpec(burst_every_s=1.0, burst_s=0.2), must_complete=False),
        Case("vehicle reboot (clock jump)", ProxySpec(clock_jump_at_s=FAULT_AT_S), must_complete=False),
        Case("second autopilot", ProxySpec(second_autopilot_at_s=FAULT_AT_S)),
        Case("spoofed heartbeat", ProxySpec(spoof_at_s=FAULT_AT_S)),
        Case("video corrupt 2 s", video="corrupt", must_complete=False),
        Case("video frozen 2 s", camera="freeze", must_complete=False),
        Case("video black 2 s", camera="black", must_complete=False),
        Case("video resolution change 2 s", video="resize", must_complete=False),
        Case("video stall 2 s", camera="stall", must_complete=False),
    ]


QUICK = ("2000 mutated frames + loss 20 %", "loss 50 %", "vehicle reboot (clock jump)", "spoofed heartbeat",
         "second autopilot", "video corrupt 2 s", "video frozen 2 s")


def fmt_table(rows: list[Outcome]) -> str:
    head = ("fault", "crash?", "failsafe action", "reaction", "records lost", "outcome")
    body = [(r.name, "CRASH" if r.crash else "no", r.failsafe,
             "-" if r.reaction_s is None else f"{r.reaction_s:.2f} s", r.records_lost,
             r.outcome + ("" if r.ok else "  ** " + "; ".join(r.problems))) for r in rows]
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    lines += ["| " + " | ".join(row) + " |" for row in body]
    return "\n".join(lines)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--quick", action="store_true", help="a subset, shorter flights, 3 kills")
    p.add_argument("--mutations", type=int, default=None, help="mutated frames (default 10^5, quick 2000)")
    p.add_argument("--kills", type=int, default=None, help="kill -9 runs (default 20, quick 3)")
    p.add_argument("--follow", type=float, default=None,
                   help="s of following per flight (default 10, quick 4)")
    p.add_argument("--only", action="append", default=[], help="run only the cases with these names")
    p.add_argument("--json", type=Path, help="write every outcome's details here")
    p.add_argument("--seed", type=int, default=1)
    args = p.parse_args()
    logging.basicConfig(level=logging.ERROR)
    raise_priority()  # as `groundstation sim` does (inherited by the simulator and the proxy)
    follow = args.follow or (4.0 if args.quick else 10.0)
    mutations = args.mutations or (2000 if args.quick else 100_000)
    kills = args.kills if args.kills is not None else (3 if args.quick else 20)
    flight_s = follow + 14.0  # take-off, settle and landing around the follow
    all_cases = cases(mutations, flight_s)
    if args.quick:
        combo = Case(f"{mutations} mutated frames + loss 20 %", ProxySpec(
            loss=0.2, mutations=mutations, mutation_rate_hz=mutations / flight_s), start="connected")
        all_cases = [combo] + [c for c in all_cases if c.name in QUICK]
    if args.only:
        all_cases = [c for c in all_cases if c.name in args.only]
    root = Path(tempfile.mkdtemp(prefix="bench-faults-"))
    rows: list[Outcome] = []
    follow_sim_t = None
    t0 = time.monotonic()
    load0 = os.getloadavg()
    for case in all_cases:
        at = (follow_sim_t if follow_sim_t is not None else 14.0) + FAULT_AT_S
        print(f"... {case.name}", file=sys.stderr, flush=True)
        out = run_flight(case, follow, root, camera_at_sim_s=at)
        follow_sim_t = follow_sim_t or out.detail.get("following_sim_t")
        rows.append(out)
        print(f"    {out.failsafe}; {out.outcome}" + ("" if out.ok else f"  ** {out.problems}"),
              file=sys.stderr, flush=True)
    if not args.only or "disk full" in args.only:
        print("... disk full", file=sys.stderr, flush=True)
        rows.append(run_disk_full(follow, root))
    if kills:
        print(f"... kill -9 × {kills}", file=sys.stderr, flush=True)
        rows.append(kill9_campaign(root, kills, args.seed))
    load = os.getloadavg()
    print(f"\nfault-injection campaign, {'quick' if args.quick else 'full'}: {follow:.0f} s of following "
          f"per flight, {time.monotonic() - t0:.0f} s wall, load average {load0[0]:.1f} at the start, "
          f"{load[0]:.1f} at the end ({os.cpu_count()} CPUs)\n")
    print(fmt_table(rows))
    if args.json:
        args.json.write_text(json.dumps([r.__dict__ for r in rows], indent=1, default=str))
    bad = [r for r in rows if not r.ok]
    print(f"\n{len(rows) - len(bad)}/{len(rows)} cases as required" + ("" if not bad else ": FAILED " +
          ", ".join(r.name for r in bad)))
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
