"""Exit codes of every ``groundstation`` subcommand."""

from __future__ import annotations

import enum


class ExitCode(enum.IntEnum):
    OK = 0
    FAILED = 1
    """the run ended in a failure it reports (collision, failsafe abort, test not passed)"""
    USAGE = 2
    """bad usage or configuration"""
    PREFLIGHT = 3
    """pre-flight checks failed"""
    NO_LINK = 4
    """link or video could not be established"""
    INTERRUPTED = 130
    """Ctrl-C"""
