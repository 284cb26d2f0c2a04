"""Write PNG figures of a flight log (like the paper's Fig. 3, 4 and 6)."""

from __future__ import annotations

import argparse
from pathlib import Path

from groundstation.cli.exits import ExitCode
from groundstation.logs.plots import write_plots


def register(p: argparse.ArgumentParser) -> None:
    p.add_argument("logdir", type=Path, help="a flight log folder")
    p.add_argument("--out", type=Path, required=True, help="output folder for the PNG files")


def run(args: argparse.Namespace) -> int:
    for path in write_plots(args.logdir, args.out):
        print(path)
    return ExitCode.OK
