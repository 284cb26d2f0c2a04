"""Which HTTP requests reach the dashboard: Origin and Host checks, and the token-in-URL login.

A web page open in the operator's browser can open a WebSocket to 127.0.0.1:8080; the browser then
sends that page's ``Origin``. A DNS-rebinding page (evil.example resolving to 127.0.0.1) sends its
own name as ``Host``. :class:`OriginPolicy` refuses both before viser sees the request (HTTP 403):

- ``Host`` must name this dashboard: one of its names (on loopback 127.0.0.1, localhost and ::1 are
  equivalent; beyond loopback the bind address and this machine's host names) or the IP literal
  the connection arrived on, with the port it serves; or the host:port of an extra allowed origin.
- ``Origin``, when present, must be ``http(s)://`` such a host and port, or one of
  ``web.allowed_origins``. A missing Origin is allowed: browsers always send one on a WebSocket
  upgrade, so only a non-browser client omits it, and control still needs the token. ``null``
  (sandboxed frames, file://) is refused.

:func:`make_gate` turns the policy into the hook of :func:`web._viser_infra.start_guarded_server`
and adds the login of ``GET /?token=...`` (as Jupyter does): the right token answers with a redirect
to the same page without the token and an HttpOnly, SameSite=Strict session cookie for this port;
the tab's WebSocket then carries the cookie and the tab is unlocked when it connects.
"""

from __future__ import annotations

import http
import ipaddress
import logging
import secrets
import socket
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from urllib.parse import parse_qsl, urlencode, urlsplit

from websockets.asyncio.server import ServerConnection
from websockets.datastructures import Headers
from websockets.http11 import Request, Response

from web._viser_infra import Gate, local_ip, peer_ip
from web.access import is_loopback

log = logging.getLogger(__name__)

LOOPBACK_NAMES = frozenset({"127.0.0.1", "localhost", "::1"})
WILDCARDS = frozenset({"", "0.0.0.0", "::"})


def _norm_host(h: str) -> str:
    return h.strip().strip("[]").lower().rstrip(".")


def split_host_port(value: str, default_port: int) -> tuple[str, int] | None:
    """``"127.0.0.1:8080"``, ``"[::1]:8080"``, ``"localhost"`` → (host, port); None if malformed."""
    v = value.strip()
    if not v:
        return None
    try:
        u = urlsplit("//" + v)
        port = u.port if u.port is not None else default_port
    except ValueError:
        return None
    if u.hostname is None or u.username is not None or u.path or u.query:
        return None
    return _norm_host(u.hostname), port


def own_names(bind_host: str) -> frozenset[str]:
    """The host names a browser may use for a dashboard bound to ``bind_host``."""
    h = _norm_host(bind_host)
    if is_loopback(h):
        return LOOPBACK_NAMES | {h}
    names = {h} - WILDCARDS
    if h in WILDCARDS:  # every interface: loopback too, and this machine's names
        names |= LOOPBACK_NAMES
        for n in (socket.gethostname(), socket.getfqdn()):
            if n:
                names.add(_norm_host(n))
    return frozenset(names)


@dataclass
class OriginPolicy:
    """Origin and Host rules of one dashboard (``port`` is set once the server has bound it)."""

    names: frozenset[str]
    port: int = 0
    extra_origins: tuple[str, ...] = ()
    _extra: frozenset[tuple[str, str, int]] = field(init=False, default=frozenset())

    def __post_init__(self) -> None:
        extra = set()
        for o in self.extra_origins:
            parsed = parse_origin(o)
            if parsed is None:
                raise ValueError(f"web.allowed_origins: {o!r} is not scheme://host[:port]")
            extra.add(parsed)
        self._extra = frozenset(extra)

    def _is_ours(self, host: str, port: int, arrived_on: str) -> bool:
        if port != self.port:
            return False
        if host in self.names:
            return True
        try:  # the IP literal the connection came in on: typed by the user, never a rebound name
            return bool(arrived_on) and ipaddress.ip_address(host) == ipaddress.ip_address(
                _norm_host(arrived_on)
            )
        except ValueError:
            return False

    def check(self, headers: Headers, arrived_on: str = "") -> str | None:
        """Why a request with these headers is refused, or None when it may pass."""
        hosts = headers.get_all("Host")
        raw_host = hosts[0] if len(hosts) == 1 else None
        hp = split_host_port(raw_host or "", 80)
        if hp is None:
            return f"bad, missing or repeated Host header {hosts!r}"
        no_port = split_host_port(raw_host or "", 0) == (hp[0], 0)
        host_ok = self._is_ours(*hp, arrived_on) or any(
            h == hp[0] and (p == hp[1] or (no_port and p == {"http": 80, "https": 443}[sch]))
            for sch, h, p in self._extra
        )
        if not host_ok:
            return f"Host {raw_host!r} is not this dashboard"
        origins = headers.get_all("Origin")
        if not origins:
            return None
        if len(origins) > 1:
            return "several Origin headers"
        o = parse_origin(origins[0])
        if o is None:
            return f"Origin {origins[0]!r} refused"
        if o in self._extra or self._is_ours(o[1], o[2], arrived_on):
            return None
        return f"Origin {origins[0]!r} is not this dashboard"


def parse_origin(value: str) -> tuple[str, str, int] | None:
    """``"http://127.0.0.1:8080"`` → ("http", "127.0.0.1", 8080); None for "null" or junk."""
    try:
        u = urlsplit(value.strip())
        port = u.port
    except ValueError:
        return None
    if u.scheme not in ("http", "https") or not u.hostname or u.path not in ("", "/"):
        return None
    if u.query or u.fragment or u.username is not None:
        return None
    return u.scheme, _norm_host(u.hostname), port or (443 if u.scheme == "https" else 80)


@dataclass
class GateStats:
    refused: int = 0
    logins: int = 0
    bad_logins: int = 0
    last_refusal: str = ""
    lock: threading.Lock = field(default_factory=threading.Lock, repr=False)


Login = Callable[[str, str], tuple[bool, str]]
"""(remote address, token) → (ok, message): the access rules' check of a token from the URL."""


def make_gate(policy: OriginPolicy, login: Login, cookie_name: str, session: str, stats: GateStats) -> Gate:
    """The hook in front of viser: Origin/Host refusal, then the token-in-URL login."""

    def refuse(status: http.HTTPStatus, why: str, ip: str) -> Response:
        with stats.lock:
            stats.refused += 1
            stats.last_refusal = why
        log.warning("dashboard: refused %s from %s: %s", status.value, ip, why)
        return Response(
            status.value,
            status.phrase,
            Headers([("Content-Type", "text/plain; charset=utf-8"), ("Connection", "close")]),
            f"{status.value} {status.phrase}: {why}\n".encode(),
        )

    def gate(connection: ServerConnection, request: Request) -> Response | None:
        ip = peer_ip(connection)
        why = policy.check(request.headers, local_ip(connection))
        if why is not None:
            return refuse(http.HTTPStatus.FORBIDDEN, why, ip)
        if request.headers.get("Upgrade", "").lower() == "websocket":
            return None
        u = urlsplit(request.path)
        query = parse_qsl(u.query, keep_blank_values=True)
        tokens = [v for k, v in query if k == "token"]
        if not tokens:
            return None
        ok, msg = login(ip, tokens[-1])
        if not ok:
            with stats.lock:
                stats.bad_logins += 1
            return refuse(http.HTTPStatus.FORBIDDEN, f"token in the URL: {msg}", ip)
        with stats.lock:
            stats.logins += 1
        rest = urlencode([(k, v) for k, v in query if k != "token"])
        location = (u.path or "/") + (f"?{rest}" if rest else "")
        return Response(
            http.HTTPStatus.SEE_OTHER.value,
            "See Other",
            Headers(
                [
                    ("Location", location),
                    (
                        "Set-Cookie",
                        f"{cookie_name}={session}; Path=/; HttpOnly; SameSite=Strict",
                    ),
                    ("Cache-Control", "no-store"),
                    ("Content-Length", "0"),
                ]
            ),
            b"",
        )

    return gate


def has_cookie(header: str, name: str, value: str) -> bool:
    """Does a Cookie header carry ``name=value``? (constant-time comparison of the value)"""
    for part in header.split(";"):
        k, _, v = part.strip().partition("=")
        if k == name and secrets.compare_digest(v.encode(), value.encode()):
            return True
    return False
