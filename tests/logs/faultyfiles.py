"""Files that fail like real storage does, swapped in for a recorder's own (tests only)."""

from __future__ import annotations

import errno
import threading


class FullDisk:
    """A file whose writes fail like a full disk (ENOSPC); fsync and close reach the real one."""

    def __init__(self, real):
        self.real = real

    def write(self, data):
        raise OSError(errno.ENOSPC, "No space left on device")

    def fileno(self):
        return self.real.fileno()

    def close(self):
        self.real.close()


class Stuck(FullDisk):
    """A file whose writes hang (a dead NFS server) until released."""

    def __init__(self, real, release: threading.Event):
        super().__init__(real)
        self.release = release
        self.entered = threading.Event()

    def write(self, data):
        self.entered.set()
        self.release.wait()
        return self.real.write(data)
