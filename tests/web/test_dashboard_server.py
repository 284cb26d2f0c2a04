"""The dashboard server without a browser: bind rule, port release, the HTTP page, its views of a
live snapshot of the simulated flight (panels, camera overlay, plots history), and who may reach it
(raw WebSocket clients: Origin/Host refusal, the token made per run, URL login, lock-out)."""

from __future__ import annotations

import asyncio
import dataclasses
import http.client
import socket
import urllib.request
from collections.abc import Callable
from typing import Any

import msgspec
import numpy as np
import pytest
import viser
from viser import _messages
from websockets.asyncio.client import connect
from websockets.exceptions import InvalidStatus

from groundstation.config.web import WebConfig
from groundstation.flight.readiness import ON_GROUND
from tests.web.headless import wait_for
from web import Dashboard, camera, glance, panels, start_dashboard
from web.access import TOKEN_ENV
from web.plots import D_STAR, D, History, T


def _port_free(port: int) -> bool:
    """Can a server listen on the port? (SO_REUSEADDR as servers use: a closed connection's
    TIME_WAIT does not count, a listening socket does.)"""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
        return True


def test_bind_beyond_loopback_without_token_is_refused(flight, no_token_env):
    """A token made up for the run does not count: beyond loopback one must be configured."""
    with pytest.raises(ValueError, match="token"):
        start_dashboard(flight.app, WebConfig(), host="0.0.0.0", port=0, token="")
    with pytest.raises(ValueError, match="token"):
        start_dashboard(flight.app, WebConfig(host="0.0.0.0", port=0))


def test_serves_the_page_and_stop_frees_the_port(flight):
    d = start_dashboard(flight.app, flight.cfg.web, port=0)
    assert isinstance(d, Dashboard)
    port = d.port
    assert port > 0 and d.url == f"http://127.0.0.1:{port}/"
    assert not _port_free(port)
    with urllib.request.urlopen(d.url, timeout=10) as r:
        assert r.status == 200 and b"<html" in r.read().lower()
    wait_for(lambda: d.stats.snapshots >= 5 and d.stats.plot_updates >= 2, 30, "dashboard updates")
    d.stop()
    assert _port_free(port)
    assert not d._thread.is_alive()
    again = start_dashboard(flight.app, flight.cfg.web, port=port)  # a busy port would shift
    try:
        assert again.port == port
    finally:
        again.stop()


def test_panels_render_a_live_snapshot(flight):
    s = wait_for(
        lambda: (x := flight.app.snapshot()) is not None and x.estimate is not None and x,
        30,
        "a snapshot with an estimate",
    )
    st = panels.status_html(s, "tab #1")
    assert s.state.value in st and 'data-testid="state"' in st
    assert "heartbeat" in panels.link_html(s) and "fps" in panels.video_html(s)
    est = panels.estimator_html(s)
    for key in ("d (d*)", "w_x", "w_z", "slope", "Lyapunov", "clearance margin", "truth"):
        assert key in est, key
    assert "region (23)" in panels.gains_html(s)
    assert panels.preflight_html(s).count("PASS") >= 3
    if s.state in ON_GROUND:  # the estimator's d on the ground is not a clearance (issue 14 §2)
        assert not s.estimate.valid and s.estimate.invalid_reason == "on the ground"
        assert panels.ABSENT in est and s.thrust_n is None and s.tilt_deg is None
        assert glance.command_text(s).count(panels.ABSENT) == 2  # nothing commanded, no number
        assert s.engage_ready and any(not c.ok for c in s.engage_ready)


def test_camera_overlay_draws_the_flow(flight):
    s = wait_for(
        lambda: (
            (x := flight.app.snapshot()) is not None and x.flow_uv0 is not None and len(x.flow_uv0) > 10 and x
        ),
        30,
        "a snapshot with tracked points",
    )
    plain = camera.overlay(s.frame, None, None, None, width_px=480, flow_scale=2.0)
    drawn = camera.overlay(s.frame, s.flow_uv0, s.flow_uv1, s.flow_inliers, width_px=480, flow_scale=2.0)
    h, w = s.frame.shape[:2]
    assert drawn.shape == (round(h * 480 / w), 480, 3) and drawn.dtype == np.uint8
    changed = np.any(drawn != plain, axis=2)
    assert changed.mean() > 0.002  # vectors and points were drawn
    green = (drawn[..., 1] > 150) & (drawn[..., 0] < 120) & (drawn[..., 2] < 120)
    assert green.sum() > 50  # inliers in green


def test_plot_history_keeps_the_window(flight):
    hist = History(capacity=16)
    s = wait_for(lambda: flight.app.snapshot(), 30, "a snapshot")
    assert hist.add(s) and not hist.add(s)  # one row per snapshot time
    assert hist.window(40.0)[0, D_STAR] == pytest.approx(s.d_star_m)
    if s.estimate is not None and s.estimate.valid:
        assert hist.window(40.0)[0, D] == pytest.approx(s.estimate.d_m)
    else:  # not valid (on the ground): a gap in the plot, not a number
        assert np.isnan(hist.window(40.0)[0, D])
    last = s
    while hist.n < 16 or hist._n < 24:  # wrap the ring
        s = wait_for(lambda prev=last: (x := flight.app.snapshot()) is not prev and x, 10, "a new snapshot")
        last = s
        hist.add(s)
    rows = hist.window(1e9)
    assert rows.shape == (16, hist.window(1e9).shape[1])
    assert np.all(np.diff(rows[:, T]) > 0)  # oldest first across the wrap
    span = rows[-1, T] - rows[0, T]
    short = hist.window(span / 2)
    assert 2 <= len(short) < 16 and short[-1, T] == rows[-1, T]


# --- who may reach the dashboard: Origin/Host, the token, lock-out ------------------------------

SUBPROTOCOL = f"viser-v{viser.__version__}"


def _camera_message() -> bytes:
    """What viser's page sends first: viser counts a client as connected from this message on."""
    m = _messages.ViewerCameraMessage(
        wxyz=(1.0, 0.0, 0.0, 0.0),
        position=(0.0, 0.0, -5.0),
        fov=1.0,
        near=0.01,
        far=100.0,
        image_height=480,
        image_width=640,
        look_at=(0.0, 0.0, 0.0),
        up_direction=(0.0, 0.0, -1.0),
    )
    return msgspec.msgpack.encode(m.as_serializable_dict())


async def _open_tab(
    d: Dashboard,
    *,
    origin: str | None,
    host: str | None = None,
    cookie: str | None = None,
    while_open: Callable[[int], object] = lambda cid: None,
) -> tuple[int, int | None]:
    """A raw WebSocket client posing as a tab: (HTTP status, the viser client id it became);
    ``while_open(cid)`` runs (in a thread) while the tab is still connected."""
    uri = f"ws://{host}/" if host else f"ws://127.0.0.1:{d.port}/"
    kw: dict[str, Any] = {"origin": origin} if origin else {}
    before = set(d.tabs)
    try:
        async with connect(
            uri,
            subprotocols=[SUBPROTOCOL],
            host="127.0.0.1",
            port=d.port,
            open_timeout=30,
            additional_headers={"Cookie": cookie} if cookie else None,
            **kw,
        ) as ws:
            await ws.send(_camera_message())
            new = await asyncio.to_thread(
                wait_for, lambda: set(d.tabs) - before, 30, "the dashboard to build the tab"
            )
            (cid,) = new
            await asyncio.to_thread(while_open, cid)
            return 101, cid
    except InvalidStatus as e:
        return e.response.status_code, None


def _get(port: int, path: str, headers: dict[str, str] | None = None) -> http.client.HTTPResponse:
    c = http.client.HTTPConnection("127.0.0.1", port, timeout=30)
    c.request("GET", path, headers=headers or {})
    r = c.getresponse()
    r.read()
    c.close()
    return r


@pytest.fixture
def no_token_env(monkeypatch):
    monkeypatch.delenv(TOKEN_ENV, raising=False)


def test_foreign_origin_or_host_cannot_connect_own_origin_is_watch_only(flight, no_token_env):
    web = dataclasses.replace(flight.cfg.web, token="", token_file="")
    with start_dashboard(flight.app, web, port=0) as d:
        evil = asyncio.run(_open_tab(d, origin="http://evil.example"))
        rebound = asyncio.run(_open_tab(d, origin=None, host=f"evil.example:{d.port}"))
        assert evil == (403, None) and rebound == (403, None)
        assert d.gate_stats.refused == 2 and not d.tabs and d.access.controller is None
        # the page itself is refused to a rebound name too
        assert _get(d.port, "/", {"Host": f"evil.example:{d.port}"}).status == 403
        # our own origin connects, and without the token it is watch-only

        def watch_only(cid: int) -> None:
            assert "watch-only" in (d.access.may_control(cid) or "")
            assert "watch-only" in (d.access.may_abort(cid) or "")
            assert d.access.controller is None and cid in d.tabs

        assert asyncio.run(_open_tab(d, origin=f"http://localhost:{d.port}", while_open=watch_only))[0] == 101


def test_a_random_token_is_made_and_the_url_login_unlocks(flight, no_token_env):
    web = dataclasses.replace(flight.cfg.web, token="", token_file="")
    with start_dashboard(flight.app, web, port=0) as d, start_dashboard(flight.app, web, port=0) as d2:
        assert d.token.generated and len(d.token.value) >= 24 and d.token.value != d2.token.value
        assert d.login_url == f"http://127.0.0.1:{d.port}/?token={d.token.value}"
        assert _get(d.port, "/?token=wrong").status == 403
        r = _get(d.port, f"/?fixedDpr=0.5&token={d.token.value}")
        assert r.status == 303 and r.getheader("Location") == "/?fixedDpr=0.5"
        cookie = r.getheader("Set-Cookie") or ""
        assert "HttpOnly" in cookie and "SameSite=Strict" in cookie
        assert d.token.value not in cookie  # a session key, not the token
        pair = cookie.split(";")[0]

        def in_control(cid: int) -> None:
            assert d.access.unlocked(cid) and d.access.controller == cid
            assert d.access.may_control(cid) is None

        own = f"http://127.0.0.1:{d.port}"
        assert asyncio.run(_open_tab(d, origin=own, cookie=pair, while_open=in_control))[0] == 101
        # released when the tab went: the server sees the disconnect on its own thread
        wait_for(lambda: d.access.controller is None, 10.0, "control released after the tab closed")

        def watch_only(cid: int) -> None:
            assert not d2.access.unlocked(cid)

        # the same cookie means nothing to another dashboard
        own2 = f"http://127.0.0.1:{d2.port}"
        assert asyncio.run(_open_tab(d2, origin=own2, cookie=pair, while_open=watch_only))[0] == 101


def test_url_token_guesses_lock_the_address_out_across_connections(flight, no_token_env):
    web = dataclasses.replace(
        flight.cfg.web, token="", token_file="", unlock_attempts=3, unlock_lockout_s=60.0
    )
    with start_dashboard(flight.app, web, port=0) as d:
        for _ in range(3):  # every try a new TCP connection, as a reloading page makes
            assert _get(d.port, "/?token=guess").status == 403
        assert _get(d.port, f"/?token={d.token.value}").status == 403  # even the right one
        assert d.access.check_token("127.0.0.1", d.token.value)[1].startswith("too many")
        # a new tab from the same address inherits the lock-out

        def locked(cid: int) -> None:
            ok, msg, _ = d.access.unlock(cid, d.token.value)
            assert not ok and "wait" in msg

        assert asyncio.run(_open_tab(d, origin=f"http://127.0.0.1:{d.port}", while_open=locked))[0] == 101


def test_configured_token_from_the_environment(flight, monkeypatch):
    monkeypatch.setenv(TOKEN_ENV, "env-operator-token")
    web = dataclasses.replace(flight.cfg.web, token="", token_file="")
    with start_dashboard(flight.app, web, port=0) as d:
        assert not d.token.generated and d.token.value == "env-operator-token"
        assert _get(d.port, "/?token=env-operator-token").status == 303
