"""The audible failsafe alert (issue 14 §4): the page script, and a tab's beep only while its box is
ticked, seen on the wire by a raw WebSocket client of a real viser server (no flight needed)."""

from __future__ import annotations

import asyncio
import time

import pytest
import viser
import zstandard
from websockets.asyncio.client import connect

from tests.web.headless import wait_for
from tests.web.test_dashboard_server import SUBPROTOCOL, _camera_message
from web.alert import CHECK_TONES, FAILSAFE_TONES, FailsafeSound, tone_js


def test_tone_script_plays_the_tones_and_counts_them():
    js = tone_js(FAILSAFE_TONES)
    assert "beep(0.000, 880.0);" in js and "beep(0.250, 660.0);" in js
    assert "new AC()" in js and "ctx.resume()" in js and "dataset.gsAlerts" in js
    assert "dataset.gsAlertChecks" in tone_js(CHECK_TONES, counter="gsAlertChecks")
    for bad in (dict(volume=0.0), dict(volume=1.5), dict(beep_s=0.0), dict(counter="x; alert(1)")):
        with pytest.raises(ValueError):
            tone_js(FAILSAFE_TONES, **bad)
    with pytest.raises(ValueError):
        tone_js(((5.0, 0.0),))
    with pytest.raises(ValueError):
        tone_js(())


def _scripts(frame: bytes) -> list[bytes]:
    """The msgpack of one viser frame ([inner len][compressed len][zstd msgpack][buffers])."""
    n, c = int.from_bytes(frame[:8], "little"), int.from_bytes(frame[8:16], "little")
    return [zstandard.ZstdDecompressor().decompress(frame[16:16 + c], max_output_size=n)]


def test_a_tab_beeps_on_a_failsafe_only_with_its_box_ticked():
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    port = server.get_port()
    clients: list[viser.ClientHandle] = []
    server.on_client_connect(clients.append)
    beeps: list[int] = []

    async def tab() -> bytes:
        async with connect(f"ws://127.0.0.1:{port}/", subprotocols=[SUBPROTOCOL],
                           open_timeout=30) as ws:
            await ws.send(_camera_message())
            client = await asyncio.to_thread(wait_for, lambda: clients and clients[0], 30, "the tab")
            sound = FailsafeSound(client, client.gui, order=1.0)
            beeps.append(sound.failsafe())  # off by default: no beep
            sound.box.value = True  # as the page's tick sets it
            beeps.append(sound.failsafe())
            beeps.append(sound.played)
            got = b""
            t_end = time.monotonic() + 3.0
            while time.monotonic() < t_end and got.count(b"880.0") < 1:
                try:
                    frame = await asyncio.wait_for(ws.recv(), timeout=0.5)
                except TimeoutError:
                    continue
                got += b"".join(_scripts(frame))
            return got

    try:
        wire = asyncio.run(tab())
    finally:
        server.stop()
    assert beeps == [False, True, 1]
    assert b"RunJavascriptMessage" in wire and wire.count(b"beep(0.000, 880.0)") == 1
    assert b"Sound on failsafes" in wire  # the checkbox went to that tab
