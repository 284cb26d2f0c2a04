"""The dashboard's one reach into viser's internals (web/_viser_infra.py), on a bare viser server
and a raw websockets client: these fail loudly if a viser or websockets upgrade breaks the gate
in front of the WebSocket upgrade or the client's handshake lookup."""

from __future__ import annotations

import asyncio
import urllib.error
import urllib.request

import pytest
import viser
import websockets.asyncio.server as ws_server
from websockets.asyncio.client import connect
from websockets.datastructures import Headers
from websockets.exceptions import InvalidStatus
from websockets.http11 import Response

from tests.web.headless import wait_for
from web._viser_infra import client_handshake, start_guarded_server

SUBPROTOCOL = f"viser-v{viser.__version__}"
ORIGINAL_SERVE = ws_server.serve


async def _open(port: int, *, origin: str | None = None, host: str | None = None) -> int:
    """Open a WebSocket like viser's client; 101 when upgraded, else the refusal's HTTP status."""
    uri = f"ws://{host}/" if host else f"ws://127.0.0.1:{port}/"
    kw = {"origin": origin} if origin else {}
    try:
        async with connect(
            uri, subprotocols=[SUBPROTOCOL], host="127.0.0.1", port=port, open_timeout=20, **kw
        ):
            return 101
    except InvalidStatus as e:
        return e.response.status_code


@pytest.fixture
def guarded():
    seen = []

    def gate(connection, request):
        seen.append(request.headers.get("Origin"))
        if request.headers.get("Origin") == "http://evil.example":
            return Response(403, "Forbidden", Headers(), b"no\n")
        return None

    server = start_guarded_server(gate, host="127.0.0.1", port=0, verbose=False)
    yield server, seen
    server.stop()


def test_gate_sees_every_request_and_refuses_before_viser(guarded) -> None:
    server, seen = guarded
    port = server.get_port()
    assert asyncio.run(_open(port, origin="http://evil.example")) == 403
    assert asyncio.run(_open(port, origin=f"http://127.0.0.1:{port}")) == 101
    with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=20) as r:  # viser's page
        assert r.status == 200 and b"<html" in r.read().lower()
    req = urllib.request.Request(f"http://127.0.0.1:{port}/", headers={"Origin": "http://evil.example"})
    with pytest.raises(urllib.error.HTTPError) as exc:
        urllib.request.urlopen(req, timeout=20)
    assert exc.value.code == 403
    assert seen.count("http://evil.example") == 2 and len(seen) == 4
    assert ws_server.serve.__module__ == "websockets.asyncio.server"  # the original is back


def test_client_handshake_gives_the_address_and_headers(guarded) -> None:
    server, _ = guarded
    port = server.get_port()
    live = server._websock_server._live_connections  # what client_handshake reads

    async def hold() -> None:
        async with connect(
            f"ws://127.0.0.1:{port}/",
            subprotocols=[SUBPROTOCOL],
            additional_headers={"Cookie": "a=1; gs=x"},
            open_timeout=20,
        ):
            await asyncio.to_thread(wait_for, lambda: live, 20, "viser to register the client")
            (cid,) = list(live)
            hs = client_handshake(server, cid)
            assert hs.remote_ip == "127.0.0.1"
            assert hs.headers["cookie"] == "a=1; gs=x"

    asyncio.run(hold())
    with pytest.raises(RuntimeError):
        client_handshake(server, 12345)


def test_refuses_to_run_unguarded_if_viser_stops_calling_serve(monkeypatch) -> None:
    """A viser that no longer starts its server through the wrapped serve: no silent fallback."""
    real = viser.ViserServer

    def unguarded(**kw):
        ws_server.serve = ORIGINAL_SERVE  # bypasses the wrapper
        return real(**kw)

    monkeypatch.setattr(viser, "ViserServer", unguarded)
    with pytest.raises(RuntimeError, match="Origin/Host check could not be installed"):
        start_guarded_server(lambda c, r: None, host="127.0.0.1", port=0, verbose=False)
