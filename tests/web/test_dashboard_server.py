"""The dashboard server without a browser: bind rule, port release, the HTTP page, and its
views of a live snapshot of the simulated flight (panels, camera overlay, plots history)."""

from __future__ import annotations

import socket
import urllib.request

import numpy as np
import pytest

from groundstation.config.web import WebConfig
from tests.web.headless import wait_for
from web import Dashboard, camera, panels, start_dashboard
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


def test_bind_beyond_loopback_without_token_is_refused(flight):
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


def test_camera_overlay_draws_the_flow(flight):
    s = wait_for(
        lambda: (
            (x := flight.app.snapshot()) is not None
            and x.flow_uv0 is not None
            and len(x.flow_uv0) > 10
            and x
        ),
        30,
        "a snapshot with tracked points",
    )
    plain = camera.overlay(s.frame, None, None, None, width_px=480, flow_scale=2.0)
    drawn = camera.overlay(
        s.frame, s.flow_uv0, s.flow_uv1, s.flow_inliers, width_px=480, flow_scale=2.0
    )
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
    if s.estimate is not None:
        assert hist.window(40.0)[0, D] == pytest.approx(s.estimate.d_m)
    last = s
    while hist.n < 16 or hist._n < 24:  # wrap the ring
        s = wait_for(
            lambda prev=last: (x := flight.app.snapshot()) is not prev and x, 10, "a new snapshot"
        )
        last = s
        hist.add(s)
    rows = hist.window(1e9)
    assert rows.shape == (16, hist.window(1e9).shape[1])
    assert np.all(np.diff(rows[:, T]) > 0)  # oldest first across the wrap
    span = rows[-1, T] - rows[0, T]
    short = hist.window(span / 2)
    assert 2 <= len(short) < 16 and short[-1, T] == rows[-1, T]
