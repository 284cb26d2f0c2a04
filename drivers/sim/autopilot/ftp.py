"""MAVLink FTP (FILE_TRANSFER_PROTOCOL) as far as the emulator serves it: reading the few virtual
files its personality offers (ArduPilot: ``@PARAM/param.pck``, the packed parameter table that
MAVProxy and Mission Planner fetch before falling back to PARAM_REQUEST_LIST), nothing else.

As ArduPilot's GCS_FTP.cpp: OpenFileRO answers the file size; ReadFile one chunk at an offset;
BurstReadFile chunks from an offset to the end of the file, the last one with ``burst_complete``,
then a NAK EndOfFile; TerminateSession and ResetSessions close the file. A path it does not have,
or a read with no file open, is a NAK FileNotFound (ArduPilot maps ENOENT to it); a write or any
other operation a NAK (writes: FileNotFound, unknown opcodes: Fail). The capability bit
(MAV_PROTOCOL_CAPABILITY_FTP) stays clear, as the emulator is no file server.

The payload is the MAVLink FTP header (mavlink.io/en/services/ftp.html): ``<HBBBBBBI`` = seq,
session, opcode, size, req_opcode, burst_complete, padding, offset, then ``size`` data bytes,
padded to 251. A reply carries ``seq + 1`` (each further burst chunk one more), the request's
session and its opcode in ``req_opcode``; a NAK's data is one error-code byte.
"""

from __future__ import annotations

import enum
import struct
from collections.abc import Callable

HEADER = struct.Struct("<HBBBBBBI")
PAYLOAD_LEN = 251
DATA_MAX = PAYLOAD_LEN - HEADER.size
"""239 bytes of data per message"""


class Op(enum.IntEnum):
    TERMINATE_SESSION = 1
    RESET_SESSIONS = 2
    LIST_DIRECTORY = 3
    OPEN_FILE_RO = 4
    READ_FILE = 5
    CREATE_FILE = 6
    WRITE_FILE = 7
    REMOVE_FILE = 8
    CREATE_DIRECTORY = 9
    REMOVE_DIRECTORY = 10
    OPEN_FILE_WO = 11
    TRUNCATE_FILE = 12
    RENAME = 13
    CALC_FILE_CRC32 = 14
    BURST_READ_FILE = 15
    ACK = 128
    NAK = 129


class FtpError(enum.IntEnum):
    FAIL = 1
    END_OF_FILE = 6
    FILE_NOT_FOUND = 10


_NO_FILE = {Op.LIST_DIRECTORY, Op.CREATE_FILE, Op.REMOVE_FILE, Op.CREATE_DIRECTORY,
            Op.REMOVE_DIRECTORY, Op.OPEN_FILE_WO, Op.TRUNCATE_FILE, Op.RENAME, Op.CALC_FILE_CRC32,
            Op.WRITE_FILE}
"""operations on paths or files that do not exist here"""


def _pack(seq: int, session: int, opcode: Op, req_opcode: int, data: bytes = b"", *,
          offset: int = 0, burst_complete: bool = False) -> bytes:
    head = HEADER.pack(seq & 0xFFFF, session, int(opcode), len(data), req_opcode,
                       int(burst_complete), 0, offset & 0xFFFFFFFF)
    return (head + data).ljust(PAYLOAD_LEN, b"\0")


class FtpServer:
    """One open read-only file at a time. ``files(path)`` gives a file's bytes (taken once, at
    OpenFileRO, so that every chunk of a transfer comes from the same snapshot) or None."""

    def __init__(self, files: Callable[[str], bytes | None]):
        self._files = files
        self._data: bytes | None = None

    def handle(self, payload: bytes) -> list[bytes]:
        """The reply payloads to a request payload, in order (none to a stray reply)."""
        if len(payload) < HEADER.size:
            return []
        seq, session, opcode, size, _, _, _, offset = HEADER.unpack_from(payload)
        data = payload[HEADER.size:HEADER.size + size]

        def nak(err: FtpError, at: int = 0, n: int = 1) -> bytes:
            return _pack(seq + n, session, Op.NAK, opcode, bytes([int(err)]), offset=at)

        if opcode in (Op.ACK, Op.NAK):
            return []
        if opcode in (Op.TERMINATE_SESSION, Op.RESET_SESSIONS):
            self._data = None
            return [_pack(seq + 1, session, Op.ACK, opcode)]
        if opcode == Op.OPEN_FILE_RO:
            path = data.split(b"\0", 1)[0].decode("utf-8", "replace")
            content = self._files(path)
            if content is None:
                return [nak(FtpError.FILE_NOT_FOUND)]
            self._data = content
            return [_pack(seq + 1, session, Op.ACK, opcode, struct.pack("<I", len(content)))]
        if opcode in (Op.READ_FILE, Op.BURST_READ_FILE):
            if self._data is None:
                return [nak(FtpError.FILE_NOT_FOUND)]
            chunk = min(size, DATA_MAX) if size else DATA_MAX
            if opcode == Op.READ_FILE:
                piece = self._data[offset:offset + chunk]
                if not piece:
                    return [nak(FtpError.END_OF_FILE, offset)]
                return [_pack(seq + 1, session, Op.ACK, opcode, piece, offset=offset)]
            return self._burst(seq, session, offset, chunk)
        return [nak(FtpError.FILE_NOT_FOUND if opcode in _NO_FILE else FtpError.FAIL)]

    def _burst(self, seq: int, session: int, offset: int, chunk: int) -> list[bytes]:
        assert self._data is not None
        out = []
        at, n = offset, 1
        while True:
            piece = self._data[at:at + chunk]
            if not piece:
                out.append(_pack(seq + n, session, Op.NAK, Op.BURST_READ_FILE,
                                 bytes([int(FtpError.END_OF_FILE)]), offset=at))
                return out
            last = len(piece) < chunk
            out.append(_pack(seq + n, session, Op.ACK, Op.BURST_READ_FILE, piece, offset=at,
                             burst_complete=last))
            at += len(piece)
            n += 1
