"""The one place that depends on viser's internals (viser 1.1.1, websockets 16).

viser has no hook in front of its WebSocket upgrade and does not tell its callbacks where a client
connects from. Two small reaches fill that gap:

- :func:`start_guarded_server`: while a :class:`viser.ViserServer` is constructed (its constructor
  blocks until the port is bound), ``websockets.asyncio.server.serve`` is wrapped so that every
  call viser makes (one per port it tries) gets ``gate`` chained in front of viser's own
  ``process_request``. The gate sees every HTTP request, upgrades included, before viser does and
  may answer it (403 for a foreign Origin or Host) instead. If viser stops calling ``serve`` that
  way, the server is stopped and RuntimeError raised: the dashboard never runs unguarded.
- :func:`client_handshake`: the remote address and the handshake headers of a connected client,
  from viser's table of live connections (``WebsockServer._live_connections``).
- :func:`run_javascript`: a script run in one tab, by the message viser itself uses to load
  plotly.js (``RunJavascriptMessage``; the page runs it with ``new Function(source)()``), queued on
  the tab's own connection (``ClientHandle._websock_connection``).

tests/web/test_viser_infra.py fails loudly when either stops working.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import viser
import websockets.asyncio.server as ws_server
from websockets.asyncio.server import ServerConnection
from websockets.http11 import Request, Response

Gate = Callable[[ServerConnection, Request], Response | None]
"""Answer a request (a refusal, a redirect) or return None to hand it on to viser."""

_VISER_HANDLER_MODULE = "viser.infra._infra"
_install_lock = threading.Lock()


def _chain(gate: Gate, inner: Any) -> Callable[[ServerConnection, Request], Any]:
    def process_request(connection: ServerConnection, request: Request) -> Any:
        response = gate(connection, request)
        if response is not None:
            return response
        return None if inner is None else inner(connection, request)  # may be awaitable

    return process_request


def start_guarded_server(gate: Gate, **kwargs: Any) -> viser.ViserServer:
    """``viser.ViserServer(**kwargs)`` with ``gate`` in front of every HTTP request it serves."""
    original = ws_server.serve
    guarded = 0

    def serve(handler: Any, *args: Any, **kw: Any) -> Any:
        nonlocal guarded
        if getattr(handler, "__module__", None) == _VISER_HANDLER_MODULE:
            kw["process_request"] = _chain(gate, kw.get("process_request"))
            guarded += 1
        return original(handler, *args, **kw)

    with _install_lock:  # one construction at a time; the original is back before we return
        ws_server.serve = serve  # type: ignore[assignment,misc]
        try:
            server = viser.ViserServer(**kwargs)
        finally:
            ws_server.serve = original  # type: ignore[misc]
    if not guarded:
        server.stop()
        raise RuntimeError(
            f"viser {viser.__version__} no longer starts its server through "
            "websockets.asyncio.server.serve: the dashboard's Origin/Host check could not be "
            "installed (see web/_viser_infra.py)"
        )
    return server


@dataclass(frozen=True)
class Handshake:
    """What a tab's WebSocket upgrade request said."""

    remote_ip: str
    """the peer's address (no port): the key of per-address lock-out and rate limits"""
    headers: dict[str, str]
    """request headers, names lower-case (a repeated header: the last value)"""


def client_handshake(server: viser.ViserServer, client_id: int) -> Handshake:
    """The handshake of a connected client; RuntimeError if viser no longer keeps it where we look
    (call it from an ``on_client_connect`` callback: the connection is registered by then)."""
    live = getattr(getattr(server, "_websock_server", None), "_live_connections", None)
    if not isinstance(live, dict):
        raise RuntimeError(
            f"viser {viser.__version__}: WebsockServer._live_connections is gone (see web/_viser_infra.py)"
        )
    conn = live.get(client_id)
    if not isinstance(conn, ServerConnection) or conn.request is None:
        raise RuntimeError(f"viser client {client_id}: no live websockets connection found")
    addr = conn.remote_address
    ip = str(addr[0]) if isinstance(addr, tuple) and addr else "?"
    headers = {k.lower(): v for k, v in conn.request.headers.raw_items()}
    return Handshake(ip, headers)


def peer_ip(connection: ServerConnection) -> str:
    addr = connection.remote_address
    return str(addr[0]) if isinstance(addr, tuple) and addr else "?"


def local_ip(connection: ServerConnection) -> str:
    addr = connection.local_address
    return str(addr[0]) if isinstance(addr, tuple) and addr else ""


def run_javascript(client: viser.ClientHandle, source: str) -> None:
    """Run ``source`` in the page of ``client`` (one tab; not replayed to later tabs)."""
    from viser import _messages

    conn = getattr(client, "_websock_connection", None)
    msg_type = getattr(_messages, "RunJavascriptMessage", None)
    if conn is None or msg_type is None:
        raise RuntimeError("this viser cannot run a script in a tab (RunJavascriptMessage gone)")
    conn.queue_message(msg_type(source=source))
