"""The operator dashboard: a viser server over the flight application.

Reads come only from ``app.snapshot()`` (polled by one update thread at ``web.poll_rate_hz``); every
control goes through ``app.request(...)`` (see :mod:`web.controls`). Shared views (status panels,
plots, camera, 3D scene) are built once with ``server.gui`` / ``server.scene`` and updated once per
refresh for every tab; the controls are built per tab. Per refresh the work is a few string
comparisons, one small uplot data update per plot and, at ``web.image_rate_hz``, one JPEG.
"""

from __future__ import annotations

import logging
import os
import secrets
import socket
import threading
import time
from dataclasses import dataclass, field
from html import escape
from typing import Any
from urllib.parse import quote

import viser

from groundstation.config.web import WebConfig
from groundstation.flight.snapshot import AppSnapshot
from web import alert, camera, glance, panels, readiness
from web._viser_infra import client_handshake, start_guarded_server
from web.access import AccessControl, Handover, Token, check_bind, resolve_token
from web.controls import Containers, TabControls
from web.messages import NOTICE, Entry, MessageLog
from web.origin import GateStats, OriginPolicy, has_cookie, make_gate, own_names
from web.plots import LivePlots
from web.scene import Scene

log = logging.getLogger(__name__)


@dataclass
class DashboardStats:
    polls: int = 0
    snapshots: int = 0
    images: int = 0
    plot_updates: int = 0
    text_updates: int = 0
    errors: int = 0
    failsafe_notices: int = 0
    update_ms: list[float] = field(default_factory=list)
    """wall time of each refresh (includes waiting for the GIL)"""
    cpu_s: float = 0.0
    """CPU time of the update thread"""


class _Text:
    """An HTML element that is only re-sent when its content changed."""

    def __init__(self, handle: viser.GuiHtmlHandle) -> None:
        self.handle = handle
        self.last = ""

    def set(self, content: str) -> bool:
        if content == self.last:
            return False
        self.last = content
        self.handle.content = content
        return True


class Dashboard:
    """A running dashboard; :meth:`stop` frees the port."""

    def __init__(self, app: Any, web_cfg: WebConfig, host: str, port: int, token: Token) -> None:
        check_bind(host, "" if token.generated else token.value)
        host = host.strip().strip("[]")
        self.app = app
        self.cfg = web_cfg
        self.host = host
        self.token = token
        self._stopped = False
        self.access = AccessControl(
            token.value,
            attempts=web_cfg.unlock_attempts,
            lockout_s=web_cfg.unlock_lockout_s,
            lockout_max_s=web_cfg.unlock_lockout_max_s,
            rate_hz=web_cfg.request_rate_hz,
            burst=web_cfg.request_burst,
        )
        self.stats = DashboardStats()
        self.tabs: dict[int, TabControls] = {}
        self._tabs_lock = threading.Lock()
        self._stop = threading.Event()
        self.log = MessageLog()
        self.link_quality = glance.LinkQuality()
        self.origin = OriginPolicy(own_names(host), extra_origins=web_cfg.allowed_origins)
        self.gate_stats = GateStats()
        self._session = secrets.token_urlsafe(32)
        # a name of its own per run: cookies are per host, not per port, and two dashboards on
        # one machine must not overwrite each other's
        self._cookie = f"gs_session_{secrets.token_hex(4)}"
        gate = make_gate(
            self.origin, self.access.check_token, self._cookie, self._session, self.gate_stats
        )
        self.server = start_guarded_server(
            gate, host=host, port=port, label="groundstation", verbose=False
        )
        self.port = int(self.server.get_port())
        self.origin.port = self.port
        if port and self.port != port:
            log.warning("dashboard port %d busy: serving on %d", port, self.port)
        try:
            self._build()
        except BaseException:
            self.server.stop()
            raise
        self.server.on_client_connect(self._on_connect)
        self.server.on_client_disconnect(self._on_disconnect)
        self._thread = threading.Thread(target=self._run, name="dashboard", daemon=True)
        self._thread.start()
        log.info("dashboard at %s (operator token: %s)", self.url, token.source)

    # --- public --------------------------------------------------------------------------------

    @property
    def url(self) -> str:
        h = self.host
        if h in ("0.0.0.0", "::", ""):
            h = socket.gethostname()
        if ":" in h:
            h = f"[{h}]"
        return f"http://{h}:{self.port}/"

    @property
    def login_url(self) -> str:
        """The URL with the token (as Jupyter prints it): opening it unlocks that browser's tabs.
        For the terminal only; never log it."""
        return f"{self.url}?token={quote(self.token.value, safe='')}"

    def stop(self) -> None:
        """Stop the update thread and the server; the port is free when this returns."""
        if self._stopped:
            return
        self._stopped = True
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)
        self.server.stop()

    def __enter__(self) -> Dashboard:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # --- layout --------------------------------------------------------------------------------

    def _build(self) -> None:
        gui = self.server.gui
        app_cfg = self.app.cfg
        gui.configure_theme(control_width="large", show_share_button=False, show_logo=False)
        gui.add_html(
            f"<div><b>{escape(app_cfg.vehicle.name)}</b> · "
            f"<small>{escape(app_cfg.name)}</small></div>",
            order=0.0,
        )
        self.status = _Text(gui.add_html(panels.waiting_html(), order=2.0))
        access = gui.add_folder("Access", order=3.0)
        flight = gui.add_folder("Flight", order=4.0)
        with flight:
            self.gains_in_use = _Text(gui.add_html("", order=19.0))
            # beside the buttons (orders 20-26, per tab): why Take off / Engage are disabled
            self.readiness = _Text(gui.add_html(readiness.readiness_html(None), order=25.5))
        tuning = gui.add_folder("Set-points and gains", order=5.0, expand_by_default=True)
        # Abort and a one-line status in a small floating panel: always in view, whatever the
        # control panel's scroll position
        self.safety = gui.add_panel()
        safety_tab = self.safety.add_tab("Abort", viser.Icon.ALERT_TRIANGLE)
        with safety_tab:
            self.glance = _Text(gui.add_html("", order=2.0))
        self.safety.float(x=15, y=-15, width=330)
        with gui.add_folder("Estimator", order=6.0):
            self.estimator = _Text(gui.add_html(""))
        with gui.add_folder("Pre-arm, failsafes", order=7.0):
            self.alerts = _Text(gui.add_html(""))
        messages = gui.add_folder("Messages", order=8.0)
        with messages:  # per tab: the unread count (order 1), then the shared log
            self.messages = _Text(gui.add_html(self.log.html(), order=2.0))
        self.where = Containers(safety_tab, access, flight, tuning, messages)
        self.panel = panel = gui.add_panel()
        self._live = panel.add_tab("Live", viser.Icon.CAMERA)
        with self._live:
            self.image = gui.add_image(
                camera.placeholder(self.cfg.image_width_px),
                format="jpeg",
                jpeg_quality=self.cfg.jpeg_quality,
            )
        with panel.add_tab("Link and video", viser.Icon.ANTENNA):
            self.link = _Text(gui.add_html(""))
            self.video = _Text(gui.add_html(""))
            self.preflight = _Text(gui.add_html(""))
        panel.dock_right()
        panel.set_width(460)
        self.plots: LivePlots | None = None
        self.scene = Scene(
            self.server,
            app_cfg,
            trail_points=self.cfg.trail_points,
            trail_spacing_m=self.cfg.trail_spacing_m,
            extent_m=self.cfg.terrain_extent_m,
            width_m=self.cfg.terrain_width_m,
        )

    def _build_plots(self, s: AppSnapshot) -> None:  # at the first snapshot: d true if a truth
        with self._live:
            self.plots = LivePlots(
                self.server.gui,
                window_s=self.cfg.plot_window_s,
                sample_rate_hz=self.cfg.poll_rate_hz,
                show_truth=s.truth is not None,
            )

    # --- tabs ----------------------------------------------------------------------------------

    def _on_connect(self, client: viser.ClientHandle) -> None:
        hs = client_handshake(self.server, client.client_id)
        signed_in = has_cookie(hs.headers.get("cookie", ""), self._cookie, self._session)
        h = self.access.connect(client.client_id, hs.remote_ip, authenticated=signed_in)
        try:
            tab = TabControls(client, self.app, self.access, self.where, self._announce, self.log)
        except Exception:
            log.exception("could not build the controls of tab #%d", client.client_id)
            return
        with self._tabs_lock:
            self.tabs[client.client_id] = tab
        if h is not None:
            self._announce(h)

    def _on_disconnect(self, client: viser.ClientHandle) -> None:
        with self._tabs_lock:
            self.tabs.pop(client.client_id, None)
        h = self.access.disconnect(client.client_id)
        if h is not None:
            self._announce(h)

    def _announce(self, h: Handover) -> None:
        """A hand-over shows in every tab: its access line, the status panel, a notification, the
        message log; and a banner in the tab that lost control."""
        with self._tabs_lock:
            tabs = list(self.tabs.values())
        s = self.app.snapshot()
        when = panels.rel_time(s.t_s, s) if s is not None else time.strftime("%H:%M:%S")
        self.log.add(Entry(when, NOTICE, "station", f"control: {h.reason}"))
        for t in tabs:
            try:
                t.handover_seen(h)
                t.refresh_access()
                t.client.add_notification("Control", h.reason, auto_close_seconds=6.0, color="blue")
            except Exception:  # a tab closing meanwhile
                log.debug("hand-over notice to tab #%d failed", t.cid, exc_info=True)
        self.status.last = ""  # re-render the control line

    def _control_text(self) -> str:
        ctl = self.access.controller
        if ctl is None:
            return panels.badge("nobody in control", panels.GREY, "controller")
        since = time.monotonic() - self.access.controller_since_s
        return (
            panels.badge(f"tab #{ctl}", panels.BLUE, "controller")
            + f" <small>for {since:.0f} s</small>"
        )

    # --- the update thread ---------------------------------------------------------------------

    def _run(self) -> None:
        c = self.cfg
        period = 1.0 / c.poll_rate_hz
        every = {
            "text": 1.0 / c.status_rate_hz,
            "plot": 1.0 / c.plot_rate_hz,
            "image": 1.0 / c.image_rate_hz,
            "scene": 1.0 / c.scene_rate_hz,
            "geometry": 1.0 / c.geometry_rate_hz,
        }
        due = dict.fromkeys(every, 0.0)

        def is_due(key: str, now: float) -> bool:
            """Rates kept on the poll grid: the schedule keeps its phase, no burst after a stall."""
            if now < due[key]:
                return False
            due[key] = max(due[key] + every[key], now - 0.5 * period)
            return True

        last: AppSnapshot | None = None
        last_frames = -1
        while not self._stop.wait(period):
            self.stats.polls += 1
            try:
                s = self.app.snapshot()
                if s is None or s is last:
                    continue
                t0, c0 = time.perf_counter(), time.thread_time()
                last = s
                self.stats.snapshots += 1
                now = time.monotonic()
                if self.plots is None:
                    self._build_plots(s)
                assert self.plots is not None
                self.plots.add(s)
                # viser's event loop woken once per refresh, not per property set (~110/s)
                with self.server.atomic():
                    if is_due("plot", now):
                        self.plots.refresh()
                        self.stats.plot_updates += 1
                    new_frame = s.frame is not None and s.frames_processed != last_frames
                    if new_frame and is_due("image", now):
                        last_frames = s.frames_processed
                        self._update_image(s)
                    if is_due("scene", now):
                        self.scene.update(s, slow=is_due("geometry", now))
                    if is_due("text", now):
                        self._update_text(s)
                self._notify_failsafes(s, self.log.ingest(s))
                self.stats.update_ms.append((time.perf_counter() - t0) * 1e3)
                self.stats.cpu_s += time.thread_time() - c0
                del self.stats.update_ms[:-2000]
            except Exception:  # the dashboard must outlive a bad snapshot
                self.stats.errors += 1
                log.exception("dashboard update failed")

    def _notify_failsafes(self, s: AppSnapshot, new: list[Any]) -> None:
        """A failsafe that fires while the dashboard runs pops up in every tab (those before the
        first snapshot are only listed: :meth:`MessageLog.ingest`)."""
        if not new:
            return
        with self._tabs_lock:
            tabs = list(self.tabs.values())
        for f in new:
            title, body = panels.failsafe_notice(f, s)
            self.stats.failsafe_notices += 1
            for t in tabs:
                try:
                    alert.failsafe_notice(t, title, body)  # and the tab's beep, if it asked
                except Exception:  # a tab closing meanwhile
                    log.debug("failsafe notice to tab #%d failed", t.cid, exc_info=True)

    def _update_image(self, s: AppSnapshot) -> None:
        assert s.frame is not None
        n = 0 if s.flow_uv0 is None else len(s.flow_uv0)
        n_in = 0 if s.flow_inliers is None else int(s.flow_inliers.sum())
        cap = f"{s.video.fps:.0f} fps  {n_in}/{n} inliers  lat {s.video_latency_s * 1e3:.0f} ms"
        self.image.image = camera.overlay(
            s.frame,
            s.flow_uv0,
            s.flow_uv1,
            s.flow_inliers,
            width_px=self.cfg.image_width_px,
            flow_scale=self.cfg.flow_scale,
            caption=cap,
        )
        self.stats.images += 1

    def _update_text(self, s: AppSnapshot) -> None:
        n = 0
        n += self.status.set(panels.status_html(s, self._control_text()))
        n += self.glance.set(glance.glance_html(s, self.link_quality.update(s.link)))
        n += self.messages.set(self.log.html())
        n += self.gains_in_use.set(panels.gains_html(s))
        n += self.estimator.set(panels.estimator_html(s))
        n += self.alerts.set(panels.alerts_html(s))
        n += self.link.set(panels.link_html(s))
        n += self.video.set(panels.video_html(s))
        n += self.preflight.set(panels.preflight_html(s))
        n += self.readiness.set(readiness.readiness_html(s))
        self.stats.text_updates += n
        with self._tabs_lock:
            tabs = list(self.tabs.values())
        for t in tabs:
            try:
                t.refresh_buttons(s)
            except Exception:  # a tab closing meanwhile
                log.debug("buttons of tab #%d not refreshed", t.cid, exc_info=True)


def start_dashboard(
    app: Any,
    web_cfg: WebConfig,
    host: str | None = None,
    port: int | None = None,
    token: str | None = None,
) -> Dashboard:
    """Serve the dashboard for ``app`` (anything with ``snapshot()``, ``request()`` and ``cfg``).

    ``host`` and ``port`` override ``web_cfg``. The operator token is ``token`` if given, else
    from the environment variable GS_WEB_TOKEN, ``web.token_file`` or ``web.token``, else made at
    random for this run (``Dashboard.login_url`` carries it). Raises ValueError (ConfigError) for a
    bind beyond loopback without a configured token, or an unreadable token file.
    """
    return Dashboard(
        app,
        web_cfg,
        web_cfg.host if host is None else host,
        web_cfg.port if port is None else port,
        resolve_token(token, web_cfg.token, web_cfg.token_file, os.environ),
    )
