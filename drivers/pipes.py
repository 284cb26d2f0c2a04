"""In-process byte transports: several transports as one, and an in-memory pipe pair (lockstep
runs: simulator and ground station in one process, still through MAVLink encode/decode)."""

from __future__ import annotations

import threading
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from drivers.transport import ByteTransport


# --- several at once ------------------------------------------------------------------------------


class MultiTransport:
    """Several transports as one (a vehicle served on UDP and TCP at the same time): reads from
    all, writes to all."""

    def __init__(self, parts: list[ByteTransport]):
        if not parts:
            raise ValueError("MultiTransport needs at least one transport")
        self.parts = list(parts)

    @property
    def url(self) -> str:
        return " ".join(p.url for p in self.parts)

    def read(self) -> bytes:
        return b"".join(p.read() for p in self.parts)

    def write(self, data: bytes) -> None:
        for p in self.parts:
            p.write(data)

    def wait(self, timeout_s: float) -> bool:
        if len(self.parts) == 1:
            return self.parts[0].wait(timeout_s)
        return any(p.wait(timeout_s / len(self.parts)) for p in self.parts)

    def close(self) -> None:
        for p in self.parts:
            p.close()


# --- in-memory pipe -------------------------------------------------------------------------------


class _Channel:
    def __init__(self) -> None:
        self.buf = bytearray()
        self.cond = threading.Condition()


class PipeEnd:
    """One end of an in-memory byte pipe: what one end writes, the other reads (no loss, no
    delay)."""

    def __init__(self, rx: _Channel, tx: _Channel, name: str):
        self._rx, self._tx = rx, tx
        self._name = name
        self._closed = False
        self.bytes_written = 0

    @property
    def url(self) -> str:
        return f"memory:{self._name}"

    def read(self) -> bytes:
        with self._rx.cond:
            if not self._rx.buf:
                return b""
            data = bytes(self._rx.buf)
            self._rx.buf.clear()
            return data

    def write(self, data: bytes) -> None:
        if self._closed:
            return
        with self._tx.cond:
            self._tx.buf += data
            self.bytes_written += len(data)
            self._tx.cond.notify_all()

    def wait(self, timeout_s: float) -> bool:
        with self._rx.cond:
            if not self._rx.buf:
                self._rx.cond.wait(max(0.0, timeout_s))
            return bool(self._rx.buf)

    def close(self) -> None:
        self._closed = True


def pipe_pair(name: str = "pipe") -> tuple[PipeEnd, PipeEnd]:
    """Two connected ends ``(a, b)``: ``a.write`` → ``b.read`` and ``b.write`` → ``a.read``."""
    ab, ba = _Channel(), _Channel()
    return PipeEnd(ba, ab, f"{name}/a"), PipeEnd(ab, ba, f"{name}/b")
