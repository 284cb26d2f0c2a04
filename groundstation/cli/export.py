"""Export a flight log for other tools: ``--mcap OUT.mcap`` writes one MCAP file for Foxglove."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from groundstation.cli.exits import ExitCode


def register(p: argparse.ArgumentParser) -> None:
    p.add_argument("logdir", type=Path, help="a flight log folder (from fly/sim --log-dir)")
    p.add_argument("--mcap", type=Path, required=True, metavar="OUT.mcap",
                   help="write the log as MCAP (Foxglove: File > Open local file)")
    p.add_argument("--jpeg-quality", type=int, default=90,
                   help="JPEG quality of the re-encoded frames, 1..100 (default 90)")


def run(args: argparse.Namespace) -> int:
    from groundstation.logs.mcap_export import ExportError, export_mcap

    try:
        res = export_mcap(args.logdir, args.mcap, jpeg_quality=args.jpeg_quality)
    except ExportError as exc:
        print(f"export: {exc}", file=sys.stderr)
        return ExitCode.USAGE
    n = sum(res.counts.values())
    span = (f"{res.t_first_s:.3f}..{res.t_last_s:.3f} s" if res.t_first_s is not None
            and res.t_last_s is not None else "empty")
    print(f"{res.out}: {n} messages on {len(res.counts)} topics, log time {span}, "
          f"tlog clock: {res.clock_alignment}")
    print(f"  {res.mcap_bytes / 1e6:.2f} MB from a {res.source_bytes / 1e6:.2f} MB log "
          f"({res.mcap_bytes / max(res.source_bytes, 1):.2f}x)")
    if res.frames_unreadable:
        print(f"  {res.frames_unreadable} frames could not be read from the video", file=sys.stderr)
    for topic in sorted(res.counts):
        print(f"  {res.counts[topic]:7d}  {topic}")
    return ExitCode.OK
