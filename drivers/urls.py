"""MAVLink connection strings (pymavlink/MAVProxy and MAVSDK forms) parsed into an
:class:`Endpoint`; the accepted forms are listed in :mod:`drivers.transport`."""

from __future__ import annotations

import re
from dataclasses import dataclass

__all__ = ["Endpoint", "parse_url"]


@dataclass(frozen=True)
class Endpoint:
    kind: str
    """udpin, udpout, tcp, tcpin, serial or memory"""
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 0


_HOSTPORT = re.compile(r"^(?P<host>\[[^\]]*\]|[^:/]*):(?P<port>\d+)$")


def parse_url(url: str, default_baud: int = 57600) -> Endpoint:
    """Parse a pymavlink/MAVProxy (or MAVSDK) connection string; ``ValueError`` names the
    problem."""
    text = url.strip()
    if not text:
        raise ValueError("empty connection string")
    if text == "memory":
        return Endpoint("memory")
    scheme, sep, rest = text.partition("://")
    if not sep:
        scheme, sep, rest = text.partition(":")
        if not sep or scheme.startswith("/") or len(scheme) < 3 or scheme.upper().startswith("COM"):
            return _serial(text, default_baud)
    scheme = scheme.lower()
    aliases = {"udp": "udpin", "tcpout": "tcp", "tcpin": "tcpin", "udpin": "udpin",
               "udpout": "udpout", "tcp": "tcp", "serial": "serial"}
    if scheme not in aliases:
        raise ValueError(f"unknown connection scheme {scheme!r} in {url!r} "
                         "(known: udpin, udpout, udp, tcp, tcpin, serial device)")
    kind = aliases[scheme]
    if kind == "serial":
        return _serial(rest, default_baud)
    m = _HOSTPORT.match(rest)
    if not m:
        raise ValueError(f"{url!r}: expected {scheme}:HOST:PORT")
    host = m.group("host").strip("[]") or "0.0.0.0"
    port = int(m.group("port"))
    if not 0 <= port <= 65535:
        raise ValueError(f"{url!r}: port {port} out of range")
    if kind in ("udpout", "tcp") and host in ("", "0.0.0.0"):
        host = "127.0.0.1"
    return Endpoint(kind, host, port)


def _serial(text: str, default_baud: int) -> Endpoint:
    device, baud = text, default_baud
    for sep in (",", ":"):
        head, s, tail = text.rpartition(sep)
        if s and tail.isdigit() and head:
            device, baud = head, int(tail)
            break
    if not device:
        raise ValueError(f"{text!r}: no serial device")
    return Endpoint("serial", device=device, baud=baud)
