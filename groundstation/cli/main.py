"""The ``groundstation`` command: one subcommand per module, each with ``register`` and ``run``.

Exit codes (all subcommands): 0 success; 1 the run ended in a failure it reports (collision,
failsafe abort, test not passed); 2 bad usage or configuration; 3 pre-flight checks failed; 4 link or
video could not be established; 130 interrupted (Ctrl-C).
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from collections.abc import Sequence

import cv2

from groundstation.cli.exits import ExitCode

#: subcommand name → module providing ``register(parser)`` and ``run(args) -> int``
COMMANDS: dict[str, str] = {
    "sim": "groundstation.cli.sim",
    "fly": "groundstation.cli.fly",
    "world": "groundstation.cli.world",
    "replay": "groundstation.cli.replay",
    "export": "groundstation.cli.export",
    "plot": "groundstation.cli.plot",
    "calibrate-camera": "groundstation.cli.calibrate",
    "sitl": "groundstation.cli.sitl",
    "keygen": "groundstation.cli.keygen",
    "campaign": "groundstation.cli.campaign",
    "campaign-plot": "groundstation.cli.campaign_plot",
}


def build_parser(only: str | None = None) -> tuple[argparse.ArgumentParser, dict[str, object]]:
    """The parser with every subcommand, or with ``only`` that one (a command's module imports what
    it flies with: the campaign's Dask, the plots' matplotlib; ~2 s each time for all of them)."""
    parser = argparse.ArgumentParser(prog="groundstation", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    modules: dict[str, object] = {}
    for name, modname in COMMANDS.items():
        if only is not None and name != only:
            continue
        try:
            mod = importlib.import_module(modname)
        except ModuleNotFoundError as exc:
            if exc.name != modname:
                raise
            continue
        p = sub.add_parser(name, help=(mod.__doc__ or "").strip().splitlines()[0] if mod.__doc__ else None)
        mod.register(p)
        modules[name] = mod
    return parser, modules


def main(argv: Sequence[str] | None = None) -> int:
    args_in = list(sys.argv[1:] if argv is None else argv)
    # the subcommand is the first word that is not an option (the only global option, -v, takes
    # no value); without a known one (help, a typo) every subcommand is registered
    word = next((a for a in args_in if not a.startswith("-")), None)
    parser, modules = build_parser(word if word in COMMANDS else None)
    args = parser.parse_args(args_in)
    # one OpenCV thread: on two cores its thread pool competes with the loop, the simulator and
    # the browser, and two threads made the front-end's p99 no better (benchmarks/bench_latency.py)
    cv2.setNumThreads(1)
    level = logging.WARNING - 10 * min(args.verbose, 2)
    logging.basicConfig(level=level, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    if not args.command:
        parser.print_help()
        return ExitCode.USAGE
    from groundstation.config import ConfigError
    from groundstation.logs.storage import LogDirError

    try:
        return int(modules[args.command].run(args))  # type: ignore[attr-defined]
    except ConfigError as exc:
        print(f"configuration error: {exc}", file=sys.stderr)
        return ExitCode.USAGE
    except LogDirError as exc:
        print(f"--log-dir: {exc}", file=sys.stderr)
        return ExitCode.USAGE
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return ExitCode.INTERRUPTED
