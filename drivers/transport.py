"""Byte transports for MAVLink: UDP, TCP, serial and an in-memory pipe pair.

Connection strings follow pymavlink/MAVProxy:

- ``udpin:HOST:PORT`` (also ``udp:HOST:PORT``): bind and listen; replies go to every peer heard from
  (peers silent for ``peer_timeout_s`` are forgotten once another peer speaks).
- ``udpout:HOST:PORT``: send to HOST:PORT from an ephemeral port; whatever comes back is read.
- ``tcp:HOST:PORT``: connect (reconnects on loss); ``tcpin:HOST:PORT``: listen, serve every client.
- ``/dev/ttyUSB0,57600``, ``/dev/ttyUSB0:57600``, ``serial:/dev/ttyUSB0:57600``, ``COM3``: serial
  port (needs pyserial).
- ``memory``: see :func:`pipe_pair` (lockstep runs: simulator and ground station in one process).

MAVSDK-style URLs (``udpin://0.0.0.0:14540``) are accepted too. Every transport is non-blocking:
:meth:`ByteTransport.read` returns ``b""`` when nothing is waiting; :meth:`ByteTransport.wait`
blocks (a reader thread) until bytes arrive or the timeout passes. Write errors are counted, never
raised: MAVLink is a lossy protocol and the link-loss logic lives above.
"""

from __future__ import annotations

import errno
import logging
import os
import select
import socket
import threading
from typing import Protocol, runtime_checkable

from drivers.pipes import MultiTransport, PipeEnd, pipe_pair
from drivers.urls import Endpoint, parse_url

__all__ = ["ByteTransport", "DatagramTransport", "Endpoint", "MultiTransport", "PipeEnd", "SerialTransport",
           "TcpClientTransport", "TcpServerTransport", "UdpTransport", "open_transport", "parse_url",
           "pipe_pair"]

log = logging.getLogger(__name__)

UDP_MAX = 65535


@runtime_checkable
class ByteTransport(Protocol):
    def read(self) -> bytes:
        """Every byte waiting now (possibly several datagrams), ``b""`` when none."""
        ...

    def write(self, data: bytes) -> None: ...

    def wait(self, timeout_s: float) -> bool:
        """Block until bytes can be read or ``timeout_s`` passes; True when readable."""
        ...

    def close(self) -> None: ...

    @property
    def url(self) -> str:
        """Where this end listens or connects (with the bound port resolved)."""
        ...


@runtime_checkable
class DatagramTransport(ByteTransport, Protocol):
    """A transport that knows who sent each datagram (UDP): the link uses it to refuse messages
    carrying the vehicle's ids from another address."""

    def read_datagrams(self, limit: int = 256) -> list[tuple[tuple[str, int], bytes]]:
        """The datagrams waiting now (at most ``limit``) with their source addresses, in arrival
        order."""
        ...

    def kernel_drops(self) -> int | None:
        """Datagrams the operating system dropped before they could be read (None: unknown)."""
        ...


def open_transport(url: str, default_baud: int = 57600) -> ByteTransport:
    """Open the transport named by ``url`` (see the module docstring)."""
    ep = parse_url(url, default_baud)
    if ep.kind == "udpin":
        return UdpTransport(bind=(ep.host, ep.port))
    if ep.kind == "udpout":
        return UdpTransport(remote=(ep.host, ep.port))
    if ep.kind == "tcp":
        return TcpClientTransport(ep.host, ep.port)
    if ep.kind == "tcpin":
        return TcpServerTransport(ep.host, ep.port)
    if ep.kind == "serial":
        return SerialTransport(ep.device, ep.baud)
    raise ValueError("a memory transport comes from pipe_pair(), not from a URL")


def _wait_fds(fds: list[int], timeout_s: float) -> bool:
    if not fds:
        return False
    try:
        r, _, _ = select.select(fds, [], [], max(0.0, timeout_s))
    except (OSError, ValueError):
        return False
    return bool(r)


# --- UDP ------------------------------------------------------------------------------------------


class UdpTransport:
    """A UDP socket: ``bind`` = listen (udpin), ``remote`` = send there (udpout)."""

    def __init__(self, bind: tuple[str, int] | None = None, remote: tuple[str, int] | None = None,
                 peer_timeout_s: float = 10.0):
        if (bind is None) == (remote is None):
            raise ValueError("give exactly one of bind (udpin) or remote (udpout)")
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self._server = bind is not None
        if bind is not None:
            self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self._sock.bind(bind)
        self._remote = remote
        if remote is not None:
            self._remote = (socket.gethostbyname(remote[0]), remote[1])
        self._sock.setblocking(False)
        self._peers: dict[tuple[str, int], int] = {}
        """peer address -> read-call count when last heard (no clock needed)"""
        self._reads = 0
        self._peer_timeout_reads = max(1, int(peer_timeout_s * 400))
        self.write_errors = 0
        self._closed = False

    @property
    def url(self) -> str:
        if self._server:
            host, port = self._sock.getsockname()[:2]
            return f"udpin:{host}:{port}"
        assert self._remote is not None
        return f"udpout:{self._remote[0]}:{self._remote[1]}"

    @property
    def local_port(self) -> int:
        return int(self._sock.getsockname()[1])

    @property
    def peers(self) -> list[tuple[str, int]]:
        return list(self._peers)

    def read(self) -> bytes:
        return b"".join(d for _, d in self.read_datagrams())

    def kernel_drops(self) -> int | None:
        """Datagrams the kernel dropped for this socket because its receive buffer was full (the
        reader fell behind: a flood, a starved process), from the ``drops`` column of
        ``/proc/net/udp``; None where that is not available. They never reach us, so only the
        kernel can count them. A file read: call it about once a second, not per datagram."""
        if self._closed:
            return None
        try:
            inode = os.fstat(self._sock.fileno()).st_ino
            with open("/proc/net/udp", encoding="ascii") as f:
                next(f)
                for line in f:
                    cols = line.split()
                    if len(cols) >= 13 and cols[9] == str(inode):
                        return int(cols[-1])
        except (OSError, ValueError, StopIteration):
            return None
        return None

    def read_datagrams(self, limit: int = 256) -> list[tuple[tuple[str, int], bytes]]:
        if self._closed:
            return []
        self._reads += 1
        chunks: list[tuple[tuple[str, int], bytes]] = []
        for _ in range(max(1, limit)):
            try:
                data, addr = self._sock.recvfrom(UDP_MAX)
            except (BlockingIOError, InterruptedError):
                break
            except OSError as exc:  # ECONNREFUSED from a previous sendto: peer not up yet
                if exc.errno in (errno.ECONNREFUSED, errno.EAGAIN, errno.EWOULDBLOCK):
                    continue
                break
            if self._server:
                self._peers[addr] = self._reads
            chunks.append(((str(addr[0]), int(addr[1])), data))
        return chunks

    def write(self, data: bytes) -> None:
        if self._closed:
            return
        if self._server:
            if len(self._peers) > 1:
                stale = [a for a, n in self._peers.items()
                         if self._reads - n > self._peer_timeout_reads]
                for a in stale[: len(self._peers) - 1]:
                    del self._peers[a]
            targets = list(self._peers)
        else:
            assert self._remote is not None
            targets = [self._remote]
        for addr in targets:
            try:
                self._sock.sendto(data, addr)
            except OSError:
                self.write_errors += 1

    def wait(self, timeout_s: float) -> bool:
        return not self._closed and _wait_fds([self._sock.fileno()], timeout_s)

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._sock.close()


# --- TCP ------------------------------------------------------------------------------------------


class TcpClientTransport:
    """``tcp:HOST:PORT``: connects at construction (``OSError`` when refused); reconnects after a
    loss at most every ``reconnect_every`` read calls."""

    def __init__(self, host: str, port: int, connect_timeout_s: float = 5.0,
                 reconnect_every: int = 20):
        self._addr = (host, port)
        self._timeout = connect_timeout_s
        self._sock: socket.socket | None = None
        self._reconnect_every = reconnect_every
        self._since_loss = 0
        self.write_errors = 0
        self.reconnects = 0
        self._closed = False
        self._connect()
        if self._sock is None:
            raise ConnectionRefusedError(f"tcp:{host}:{port}: cannot connect")

    @property
    def url(self) -> str:
        return f"tcp:{self._addr[0]}:{self._addr[1]}"

    @property
    def connected(self) -> bool:
        return self._sock is not None

    def _connect(self) -> None:
        try:
            s = socket.create_connection(self._addr, timeout=self._timeout)
        except OSError:
            self._sock = None
            return
        s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        s.setblocking(False)
        self._sock = s

    def _lost(self) -> None:
        if self._sock is not None:
            self._sock.close()
        self._sock = None
        self._since_loss = 0

    def read(self) -> bytes:
        if self._closed:
            return b""
        if self._sock is None:
            self._since_loss += 1
            if self._since_loss % self._reconnect_every == 0:
                self._connect()
                if self._sock is not None:
                    self.reconnects += 1
            return b""
        chunks = []
        while True:
            try:
                data = self._sock.recv(65536)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                self._lost()
                break
            if not data:
                self._lost()
                break
            chunks.append(data)
        return b"".join(chunks)

    def write(self, data: bytes) -> None:
        if self._sock is None or self._closed:
            self.write_errors += 1
            return
        try:
            self._sock.sendall(data)
        except BlockingIOError:
            self.write_errors += 1
        except OSError:
            self.write_errors += 1
            self._lost()

    def wait(self, timeout_s: float) -> bool:
        if self._sock is None or self._closed:
            threading.Event().wait(min(timeout_s, 0.05))
            return self._sock is None and not self._closed  # let read() try a reconnect
        return _wait_fds([self._sock.fileno()], timeout_s)

    def close(self) -> None:
        self._closed = True
        self._lost()


class TcpServerTransport:
    """``tcpin:HOST:PORT``: accepts any number of clients; reads from all, writes to all."""

    def __init__(self, host: str, port: int):
        self._listen = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._listen.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._listen.bind((host, port))
        self._listen.listen(4)
        self._listen.setblocking(False)
        self._clients: list[socket.socket] = []
        self.write_errors = 0
        self.accepted = 0
        self._closed = False

    @property
    def url(self) -> str:
        host, port = self._listen.getsockname()[:2]
        return f"tcpin:{host}:{port}"

    @property
    def local_port(self) -> int:
        return int(self._listen.getsockname()[1])

    @property
    def client_count(self) -> int:
        return len(self._clients)

    def _accept(self) -> None:
        while True:
            try:
                s, _ = self._listen.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            s.setblocking(False)
            self._clients.append(s)
            self.accepted += 1

    def _drop(self, s: socket.socket) -> None:
        s.close()
        if s in self._clients:
            self._clients.remove(s)

    def read(self) -> bytes:
        if self._closed:
            return b""
        self._accept()
        chunks = []
        for s in list(self._clients):
            while True:
                try:
                    data = s.recv(65536)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:
                    self._drop(s)
                    break
                if not data:
                    self._drop(s)
                    break
                chunks.append(data)
        return b"".join(chunks)

    def write(self, data: bytes) -> None:
        for s in list(self._clients):
            try:
                s.sendall(data)
            except BlockingIOError:
                self.write_errors += 1
            except OSError:
                self.write_errors += 1
                self._drop(s)

    def wait(self, timeout_s: float) -> bool:
        if self._closed:
            return False
        return _wait_fds([self._listen.fileno()] + [s.fileno() for s in self._clients], timeout_s)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for s in list(self._clients):
            self._drop(s)
        self._listen.close()


# --- serial ---------------------------------------------------------------------------------------


class SerialTransport:
    """A serial port (telemetry radio, USB) through pyserial."""

    def __init__(self, device: str, baud: int):
        try:
            import serial
        except ImportError as exc:  # pragma: no cover - depends on the installation
            raise RuntimeError("serial links need pyserial (pip install pyserial)") from exc
        self._port = serial.Serial(device, baud, timeout=0, write_timeout=0)
        self._device, self._baud = device, baud
        self.write_errors = 0

    @property
    def url(self) -> str:
        return f"{self._device},{self._baud}"

    def read(self) -> bytes:
        try:
            n = self._port.in_waiting
            return bytes(self._port.read(n)) if n else b""
        except OSError:
            return b""

    def write(self, data: bytes) -> None:
        try:
            self._port.write(data)
        except Exception:  # pyserial raises SerialTimeoutException or OSError
            self.write_errors += 1

    def wait(self, timeout_s: float) -> bool:
        try:
            return _wait_fds([self._port.fileno()], timeout_s)
        except Exception:
            return False

    def close(self) -> None:
        self._port.close()
