"""MAVLink FTP (FILE_TRANSFER_PROTOCOL) as far as the emulator serves it: not at all, but cleanly.

The emulated autopilots hold no files, so every file operation is refused at once with a NAK, as
ArduPilot's GCS_FTP.cpp answers for a file it does not have (FileNotFound; an unknown opcode:
Fail); session housekeeping (TerminateSession, ResetSessions) is acknowledged. A ground station
that tries MAVFTP first for the parameters (MAVProxy fetches ``@PARAM/param.pck``) gets
``FileNotFound`` on its first request and falls back to PARAM_REQUEST_LIST at once instead of
waiting for its FTP timeouts. The capability bit
(MAV_PROTOCOL_CAPABILITY_FTP) stays clear.

The payload is the MAVLink FTP header (mavlink.io/en/services/ftp.html, ArduPilot's GCS_FTP.cpp):
``<HBBBBBBI`` = seq, session, opcode, size, req_opcode, burst_complete, padding, offset, then
``size`` data bytes, padded to 251. A reply carries ``seq + 1``, the request's session and its
opcode in ``req_opcode``; a NAK's data is one error-code byte.
"""

from __future__ import annotations

import enum
import struct

HEADER = struct.Struct("<HBBBBBBI")
PAYLOAD_LEN = 251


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
    FILE_NOT_FOUND = 10


_NO_FILE = {Op.LIST_DIRECTORY, Op.OPEN_FILE_RO, Op.CREATE_FILE, Op.REMOVE_FILE,
            Op.CREATE_DIRECTORY, Op.REMOVE_DIRECTORY, Op.OPEN_FILE_WO, Op.TRUNCATE_FILE,
            Op.RENAME, Op.CALC_FILE_CRC32, Op.READ_FILE, Op.WRITE_FILE, Op.BURST_READ_FILE}
"""what finds no file here: a path that does not exist (ArduPilot maps ENOENT to FileNotFound), or
a read or write with no file open (ArduPilot: FileNotFound too)"""


def _pack(seq: int, session: int, opcode: Op, req_opcode: int, data: bytes = b"") -> bytes:
    head = HEADER.pack((seq + 1) & 0xFFFF, session, int(opcode), len(data), req_opcode, 0, 0, 0)
    return (head + data).ljust(PAYLOAD_LEN, b"\0")


def reply(payload: bytes) -> bytes | None:
    """The reply payload to a request payload; None for what needs no answer (a reply, or a
    payload shorter than the header)."""
    if len(payload) < HEADER.size:
        return None
    seq, session, opcode, *_ = HEADER.unpack_from(payload)
    if opcode in (Op.ACK, Op.NAK):
        return None
    if opcode in (Op.TERMINATE_SESSION, Op.RESET_SESSIONS):
        return _pack(seq, session, Op.ACK, opcode)
    err = FtpError.FILE_NOT_FOUND if opcode in _NO_FILE else FtpError.FAIL  # ArduPilot: unknown: Fail
    return _pack(seq, session, Op.NAK, opcode, bytes([int(err)]))
