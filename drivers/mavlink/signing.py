"""MAVLink 2 message signing: the key file, the signing timestamp, SETUP_SIGNING.

The key is 32 random bytes in a file of its own, mode 0600 (``groundstation keygen PATH`` writes
one). It is read once, handed to the codec and never logged, printed or written anywhere else:
errors name the file, never its content.

The signing timestamp is, by the MAVLink specification, wall-clock time in 10 µs units since
2015-01-01 00:00 UTC; receivers refuse a new stream more than a minute behind their own timestamp
and any message not newer than the last one of its stream (replay protection). That is the one
place the ground station reads the wall clock (:func:`wall_timestamp`): the protocol defines the
field that way, and nothing else depends on it.
"""

from __future__ import annotations

import os
import secrets
import stat
import time
from pathlib import Path

from groundstation.ports import LinkError

KEY_LEN = 32
EPOCH_2015_S = 1420070400
"""2015-01-01T00:00:00Z in Unix seconds (the MAVLink signing epoch)"""


class SigningError(LinkError):
    """A key file missing, unreadable, of the wrong size or readable by others; or the vehicle
    did not start signing."""


def timestamp_from_unix_s(unix_s: float) -> int:
    """MAVLink signing timestamp (10 µs units since 2015-01-01) of a Unix time."""
    return max(0, int((unix_s - EPOCH_2015_S) * 1e5))


def wall_timestamp() -> int:
    """The signing timestamp now (wall clock: see the module docstring)."""
    return timestamp_from_unix_s(time.time())


def load_key(path: str | os.PathLike[str]) -> bytes:
    """The 32-byte key in ``path``; ``SigningError`` (naming the file only) when unusable."""
    p = Path(path)
    try:
        st = p.stat()
        data = p.read_bytes()
    except OSError as exc:
        raise SigningError(f"signing key file {p}: {exc.strerror or exc}") from None
    if len(data) != KEY_LEN:
        raise SigningError(f"signing key file {p}: {len(data)} bytes, expected {KEY_LEN}")
    if os.name == "posix" and st.st_mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise SigningError(f"signing key file {p}: readable by others (mode "
                           f"{stat.S_IMODE(st.st_mode):04o}); chmod 600 it")
    return data


def write_key(path: str | os.PathLike[str], *, overwrite: bool = False) -> None:
    """Write a new random key to ``path`` with mode 0600 (created that way: never readable by
    others, even for a moment). An existing file is kept unless ``overwrite``."""
    p = Path(path)
    flags = os.O_WRONLY | os.O_CREAT | (os.O_TRUNC if overwrite else os.O_EXCL)
    fd = os.open(p, flags, 0o600)
    try:
        os.fchmod(fd, 0o600)
        os.write(fd, secrets.token_bytes(KEY_LEN))
        os.fsync(fd)
    finally:
        os.close(fd)
