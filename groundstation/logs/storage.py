"""Where a flight log may go: the log folder's writability and free space, checked before anything
starts (the CLI: a bad ``--log-dir`` is a usage error) and again before arming (the pre-flight check
reads the recorder's :class:`~groundstation.flight.records.LogHealth`)."""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path


class LogDirError(OSError):
    """The log folder cannot be used (uncreatable, not a folder, read-only, too little space)."""


def free_bytes(folder: Path) -> int | None:
    """Free space (for an unprivileged writer) of the file system holding ``folder``; None if unknown."""
    try:
        return int(shutil.disk_usage(folder).free)
    except OSError:
        return None


def check_log_dir(base: Path, min_free_bytes: int = 0) -> int:
    """Create ``base`` if needed and prove it writable by creating and removing a file in it; returns
    its free space in bytes. Raises :class:`LogDirError` with the reason otherwise."""
    base = Path(base)
    if base.exists() and not base.is_dir():
        raise LogDirError(f"{base} is not a folder")
    try:
        base.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise LogDirError(f"{base} cannot be created: {exc.strerror or exc}") from None
    try:  # os.access() says yes to root on a read-only mount: try for real
        fd, probe = tempfile.mkstemp(prefix=".write-test-", dir=base)
        try:
            os.write(fd, b"x")
            os.fsync(fd)
        finally:
            os.close(fd)
            os.unlink(probe)
    except OSError as exc:
        raise LogDirError(f"{base} is not writable: {exc.strerror or exc}") from None
    free = free_bytes(base)
    if free is not None and free < min_free_bytes:
        raise LogDirError(f"{base} has {free / 1e6:.0f} MB free, below flight.log_min_free_mb = "
                          f"{min_free_bytes / 1e6:.0f} MB")
    return free if free is not None else -1
