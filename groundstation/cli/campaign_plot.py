"""Plot a campaign's outcome map (with region (23) and the bounds (28)) and print where the
simulation and the theory disagree."""

from __future__ import annotations

import argparse
import sys
from collections import Counter
from pathlib import Path

from groundstation.campaign import disagreements, read_results
from groundstation.campaign.plot import outcome_map
from groundstation.campaign.results import reclassify
from groundstation.cli.exits import ExitCode


def register(p: argparse.ArgumentParser) -> None:
    p.add_argument("dir", type=Path, help="a campaign's result folder (--out of `campaign`)")
    p.add_argument("--x", default="kd_over_kp", help="column on the x axis (default: kd_over_kp)")
    p.add_argument("--y", default="slope_deg", help="column on the y axis (default: slope_deg)")
    p.add_argument("--out", type=Path, default=None, help="PNG path (default: DIR/map-X-Y.png)")


def _fmt(v: object) -> str:
    return "-" if v is None else f"{v:.4g}" if isinstance(v, float) else str(v)


def run(args: argparse.Namespace) -> int:
    table = read_results(args.dir)
    if table.num_rows == 0:
        print(f"{args.dir}: no results", file=sys.stderr)
        return ExitCode.USAGE
    for col in (args.x, args.y):
        if col not in table.column_names:
            print(f"no column {col!r} (columns: {', '.join(table.column_names)})", file=sys.stderr)
            return ExitCode.USAGE
    rows = reclassify(table.to_pylist())
    safe = lambda s: s.replace("/", "_over_").replace(".", "_")  # noqa: E731
    out = args.out or args.dir / f"map-{safe(args.x)}-{safe(args.y)}.png"
    name = rows[0].get("campaign") or args.dir.name
    outcome_map(rows, out, x=args.x, y=args.y, title=f"campaign {name}: {len(rows)} runs")
    tally = Counter(r["outcome"] for r in rows)
    print(f"{len(rows)} runs: " + ", ".join(f"{k} {v}" for k, v in sorted(tally.items())))
    print(f"map: {out}")
    bad = disagreements(rows)
    print(f"simulation vs region (23): {len(rows) - tally.get('error', 0) - len(bad)} agree, "
          f"{len(bad)} disagree")
    if bad:
        head = ("run", "kD/kP", "slope_deg", "seed", "theory", "simulation", "(23) lower", "(23) upper",
                "steady err")
        print("  " + "  ".join(f"{h:>11}" for h in head))
        for d in bad:
            vals = (d["index"], d["kd_over_kp"], d["slope_deg"], d["seed"], d["theory"], d["outcome"],
                    d["region_lower"], d["region_upper"], d["d_final_rel_error"])
            print("  " + "  ".join(f"{_fmt(v):>11}" for v in vals))
    return ExitCode.OK
