"""Replay a recorded flight through the same pipeline (exact with the same config)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from groundstation.cli.exits import ExitCode
from groundstation.logs.replay import replay


def register(p: argparse.ArgumentParser) -> None:
    p.add_argument("logdir", type=Path, help="a flight log folder (from fly/sim --log-dir)")
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a config value (dotted key), e.g. control.kp=3.0",
    )
    p.add_argument("--report", type=Path, help="write the replay summary as JSON here")


def run(args: argparse.Namespace) -> int:
    if not (args.logdir / "signals.jsonl").exists():
        print(f"{args.logdir}: not a flight log (no signals.jsonl)", file=sys.stderr)
        return ExitCode.USAGE
    res = replay(args.logdir, args.overrides)
    summary = res.summary()
    verdict = "exact" if res.exact else ("differs" if args.overrides else "DIFFERS (unexpected)")
    print(
        f"replayed {res.ticks} loop ticks, {res.frames} frames: {res.commands} commands and "
        f"{res.estimates} estimates compared -> {verdict}"
    )
    print(
        f"  max |Δ command| = {res.command_max_abs_diff:.3g}, max |Δ d| = {res.estimate_max_abs_diff:.3g} m"
    )
    if args.report:
        args.report.write_text(json.dumps(summary, indent=2))
    return ExitCode.OK if (res.exact or args.overrides) else ExitCode.FAILED
