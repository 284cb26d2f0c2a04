"""The dashboard in a real browser (headless Debian chromium, Playwright) on the real simulator.

The simulator serves MAVLink over UDP and video as MJPEG over HTTP; the flight application connects
to them as to a vehicle; the dashboard serves it with an operator token. The tests run in file order
on one flight: watch-only tab (every control disabled with the reason), hand-over (the banner in
the tab that lost control, the message log), the gains check, then arm → take off → engage →
abort with the at-a-glance values; then the token in the URL, and a page of another origin refused
at the WebSocket upgrade.
A screenshot per test goes to artifacts/web/.
"""

from __future__ import annotations

import dataclasses
import http.server
import re
import threading
import time

import pytest
import viser

from groundstation.core.types import FlightMode
from groundstation.flight.fsm import FlightState
from groundstation.flight.readiness import refusal
from tests.web.headless import PAGE_QUERY, Browser, chromium_missing, click, screenshot, wait_for
from web import start_dashboard

pytestmark = [
    pytest.mark.browser,
    # a real-time flight, its dashboard and chromium's software WebGL: with a test worker beside
    # them the page's round trips grow to seconds, so they run after the parallel part, alone
    pytest.mark.alone,
    pytest.mark.skipif(chromium_missing() is not None, reason=chromium_missing() or ""),
]

TOKEN = "s3cret-operator"


# The refresh rates of a weak field laptop. On two cores the page renders everything in software
# (SwiftShader) beside the simulator and the flight loop; at the default rates a tab answered a
# script call in 0.4-0.5 s (median) and up to 1.8 s, at these in 0.24 s and up to 0.7 s
# (/tmp/diag/resp3.py in the closing note of issue 11). Every update path still runs.
LIGHT = {
    "scene_rate_hz": 2.0,
    "geometry_rate_hz": 0.5,
    "image_rate_hz": 2.0,
    "plot_rate_hz": 2.0,
    "status_rate_hz": 2.0,
}


@pytest.fixture(scope="module")
def dash(flight):
    web = dataclasses.replace(flight.cfg.web, **LIGHT)
    d = start_dashboard(flight.app, web, port=0, token=TOKEN)
    yield d
    d.stop()


@pytest.fixture(scope="module")
def browser():
    b = Browser()
    yield b
    b.close()


def text_input(page, label: str):
    """viser text inputs are not linked to their label: the input inside the label's row."""
    return page.get_by_text(label, exact=True).locator("xpath=ancestor::div[.//input][1]//input")


def unlock(page, token: str) -> None:
    text_input(page, "Operator token").fill(token)
    click(page.get_by_role("button", name="Unlock", exact=True))


def access_text(page) -> str:
    return page.locator("[data-testid=access]").inner_text()


def result_text(page) -> str:
    loc = page.locator("[data-testid=result]")
    return loc.inner_text() if loc.count() else ""


def wait_result(page, *words: str, timeout_s: float = 60.0) -> str:
    return wait_for(
        lambda: (t := result_text(page)) and all(w in t for w in words) and t,
        timeout_s,
        f"result line with {words}",
    )


@pytest.fixture(scope="module")
def operator(browser, dash):
    """The operator's tab, opened with the URL the ground station prints (.../?token=...): the
    redirect takes the token out of the address bar and leaves a session cookie that unlocks the
    tab without typing; then it takes control. The cookie is cleared afterwards, so the tabs opened
    later come watch-only (typing the token is tested with them)."""
    page = browser.page(dash.login_url)
    page.wait_for_function("() => !location.search.includes('token=')", timeout=60_000)
    wait_for(lambda: "UNLOCKED" in access_text(page) or "IN CONTROL" in access_text(page), 30,
             "the tab unlocked by the URL")
    browser.ctx.clear_cookies()
    if "IN CONTROL" not in access_text(page):
        click(page.get_by_role("button", name="Take control", exact=True))
    wait_for(lambda: "IN CONTROL" in access_text(page), 20, "the operator tab to take control")
    return page


@pytest.fixture(scope="module")
def watcher(browser, dash, operator):
    """A second tab, without the token: watch-only until it is unlocked by typing the token."""
    return browser.page(dash.url)


def test_printed_url_unlocks_the_tab_and_leaves_no_token_in_it(dash, operator):
    assert "token=" not in operator.url and PAGE_QUERY.lstrip("?") in operator.url
    assert dash.gate_stats.logins >= 1
    assert "IN CONTROL" in access_text(operator)
    screenshot(operator, "url_login")


def test_page_connects_and_shows_the_flight(flight, dash, operator):
    page = operator
    state = page.locator("[data-testid=state]")
    wait_for(lambda: state.count() and state.inner_text() == "READY", 90, "state READY in the page")
    assert (
        page.locator("[data-testid=vehicle-mode]").inner_text()
        == flight.app.snapshot().vehicle_mode.value
    )
    # camera view (a JPEG blob), six uplot charts, the 3D canvas
    page.locator("img[src^='blob:']").first.wait_for()
    wait_for(lambda: page.locator(".uplot canvas").count() >= 6, 30, "six live plots")
    assert page.locator("canvas").count() >= 7
    for label in ("d (m)", "speed (m/s)", "w_x (1/s)", "w_z (1/s)", "thrust (N)", "tilt (°)"):
        assert page.locator(".uplot").filter(has_text=label).count() == 1, label
    # at a glance, on the ground before arming: a ground speed and the link quality, but no
    # clearance (the estimate is not valid on the ground) and no height above the take-off point
    # (it is the arming point): "—", never a number
    glance = _glance(page)
    wait_for(lambda: (g := glance()) and g["glance-loss"].endswith("%") and g["glance-rtt"].endswith("ms"),
             30, "the link quality at a glance")
    g = glance()
    assert g["glance-d"] == "—" and g["glance-height"] == "—", g
    assert re.fullmatch(r"\d+\.\d\d m/s", g["glance-speed"]), g
    assert float(g["glance-loss"][:-2]) < 5.0 and g["glance-rates"].count("/") == 1, g
    assert g["glance-thrust"] == "—" and g["glance-tilt"] == "—", g  # nothing commanded yet
    # the audible failsafe alert, off by default: ticking it beeps once in this tab (the page may
    # make sound: the tick was the user's gesture)
    sound = page.get_by_label("Sound on failsafes")
    assert not sound.is_checked()
    click(sound)
    wait_for(lambda: page.evaluate("() => document.body.dataset.gsAlertChecks") == "1", 30,
             "the check beep played in the page")
    assert page.evaluate("() => window.__gsAudio.state") == "running"
    # the message log already holds the vehicle's start-up messages and the first transitions
    log_text = page.locator("[data-testid=message-log]").inner_text()
    assert "CONNECTED → READY" in log_text and "vehicle" in log_text, log_text
    assert dash.stats.errors == 0
    screenshot(page, "connected")


def test_engage_and_take_off_are_disabled_with_the_reason_before_readiness(flight, operator):
    """Issue 14 §1: on the ground, before arming, the page refuses before the click: both buttons
    are disabled, their hint and the readiness list beside them say why."""
    page = operator
    assert flight.app.snapshot().state is FlightState.READY
    engage = page.get_by_role("button", name="Engage", exact=True)
    takeoff = page.get_by_role("button", name="Take off", exact=True)
    wait_for(lambda: engage.is_disabled() and takeoff.is_disabled(), 20, "Engage and Take off disabled")
    head = page.locator("[data-testid=ready-takeoff]")
    wait_for(lambda: head.count() and head.inner_text() == "take off: not ready", 20, "the readiness list")
    checks = page.locator("[data-testid=ready-takeoff-checks]").inner_text()
    assert "READY (arm first)" in checks and "does not report armed" in checks
    assert page.locator("[data-testid=ready-engage]").inner_text() == "engage: not ready"
    assert "take off first" in page.locator("[data-testid=ready-engage]").locator("xpath=..").inner_text()
    screenshot(page, "engage_disabled_before_readiness")


CONTROLS = ("Arm", "Disarm", "Take off", "Measure latency", "Engage", "Disengage", "ABORT → LAND",
            "Apply gains", "Apply set-points")


def test_watch_only_tab_has_every_control_disabled_with_the_reason(flight, watcher):
    """Issue 14 §4: nothing to click in a watch-only tab, and it says why beside the buttons."""
    wait_for(lambda: "WATCH ONLY" in access_text(watcher), 20, "watch-only access line")
    for name in CONTROLS:
        b = watcher.get_by_role("button", name=name, exact=True)
        wait_for(b.is_disabled, 20, f"{name} disabled in the watch-only tab")
    why = watcher.locator("[data-testid=why-disabled]").inner_text()
    assert "all controls" in why and "watch-only" in why and "operator token" in why, why
    assert "watch-only" in watcher.locator("[data-testid=why-disabled-tuning]").inner_text()
    s = flight.app.snapshot()
    assert not s.armed and s.state is FlightState.READY
    screenshot(watcher, "watch_only_disabled")


def test_control_hand_over_is_visible_in_both_tabs(dash, operator, watcher):
    second = watcher
    unlock(second, TOKEN)
    wait_for(lambda: "UNLOCKED" in access_text(second), 20, "second tab unlocked, not in control")
    click(second.get_by_role("button", name="Take control", exact=True))
    wait_for(lambda: "IN CONTROL" in access_text(second), 20, "second tab in control")
    wait_for(lambda: "UNLOCKED" in access_text(operator), 20, "operator tab lost control")
    sid = dash.access.controller
    ctl = operator.locator("[data-testid=controller]")
    wait_for(lambda: ctl.inner_text() == f"tab #{sid}", 20, "status line naming the new controller")
    # the tab that lost control: a banner that stays (not only a toast), its controls disabled
    banner = operator.locator("[data-testid=lost-control]")
    wait_for(lambda: banner.count() and banner.is_visible(), 20, "the lost-control banner")
    assert "CONTROL LOST" in banner.inner_text() and f"tab #{sid}" in banner.inner_text()
    arm = operator.get_by_role("button", name="Arm", exact=True)
    wait_for(arm.is_disabled, 20, "Arm disabled in the tab without control")
    why = operator.locator("[data-testid=why-disabled]").inner_text()
    assert f"tab #{sid} has control" in why and "Take control" in why, why
    assert not operator.get_by_role("button", name="ABORT → LAND").is_disabled()  # abort stays
    assert second.locator("[data-testid=lost-control]").count() == 0
    # the message log says it too, and counts it unread
    log = operator.locator("[data-testid=message-log]")
    wait_for(lambda: f"control: tab #{sid} taken over control" in log.inner_text(), 20,
             "the hand-over in the message log")
    unread = operator.locator("[data-testid=unread]")
    assert int(unread.inner_text().split()[0]) >= 1
    screenshot(operator, "hand_over")
    time.sleep(6.5)  # longer than the hand-over toast (6 s): the banner is still there
    assert banner.is_visible()
    click(operator.get_by_role("button", name="Mark read", exact=True))
    wait_for(lambda: unread.inner_text() == "0 unread", 20, "the unread count cleared")
    click(operator.get_by_role("button", name="Take control", exact=True))
    wait_for(lambda: "IN CONTROL" in access_text(operator), 20, "operator took control back")
    wait_for(lambda: "UNLOCKED" in access_text(second), 20, "second tab sees the hand-over")
    wait_for(lambda: not banner.count() or not banner.is_visible(), 20, "the banner gone once back")
    lost = second.locator("[data-testid=lost-control]")
    wait_for(lambda: lost.count() and lost.is_visible(), 20, "the banner in the second tab")
    second.close()


def test_gain_edit_outside_region_23_is_refused(flight, operator):
    page = operator
    kd0 = flight.app.snapshot().kd
    region = page.locator("[data-testid=region]")
    kd = page.get_by_label("kD", exact=True)
    kd.fill("10")  # kD/kP = 3.6 > 2.679 (eq. 23 for 14° and a 20° window)
    kd.press("Tab")
    wait_for(
        lambda: region.inner_text() == "region (23) violated", 20, "live region (23) violation"
    )
    click(page.get_by_role("button", name="Apply gains", exact=True))
    txt = wait_result(page, "set_gains", "refused")
    assert "upper bound" in txt and "eq. (23)" in txt
    assert flight.app.snapshot().kd == kd0
    screenshot(page, "gains_refused")
    kd.fill(f"{kd0:g}")
    kd.press("Tab")
    wait_for(lambda: region.inner_text() == "region (23) satisfied", 20, "region satisfied again")


def _glance(page):
    """A function reading the at-a-glance values (test id → text), {} while not there."""
    ids = ("glance-height", "glance-d", "glance-speed", "glance-loss", "glance-rates", "glance-rtt",
           "glance-time", "glance-thrust", "glance-tilt")

    def read() -> dict[str, str]:
        out = {}
        for tid in ids:
            loc = page.locator(f"[data-testid={tid}]")
            if not loc.count():
                return {}
            out[tid] = loc.first.inner_text().strip()
        return out

    return read


def _d_plot_image(page) -> str:
    canvas = page.locator(".uplot").filter(has_text="d (m)").locator("canvas").first
    return canvas.evaluate("c => c.toDataURL()")


def _wait_engage_ready(app, timeout_s: float) -> None:
    """Until the snapshot's engage readiness passes; the failing checks in the error if not."""
    t_end = time.monotonic() + timeout_s
    why = "no snapshot"
    while time.monotonic() < t_end:
        s = app.snapshot()
        why = refusal("engage", s.engage_ready) if s is not None else why
        if why is None:
            return
        time.sleep(0.1)
    raise AssertionError(f"engage not ready after {timeout_s:g} s: {why}")


def test_arm_take_off_engage_and_abort(flight, operator):
    app, page = flight.app, operator
    # Arm: the confirmation modal, then the emulated vehicle reports armed
    click(page.get_by_role("button", name="Arm", exact=True))
    page.get_by_role("button", name="Confirm arm").wait_for()
    screenshot(page, "arm_confirm")
    click(page.get_by_role("button", name="Confirm arm"))
    wait_for(lambda: app.snapshot().armed, 60, "the vehicle to report armed")
    armed = page.locator("[data-testid=armed]")
    wait_for(lambda: armed.inner_text() == "ARMED", 20, "ARMED in the page")
    # Take off to the configured height, as soon as the page enables it (armed on the ground, the
    # vehicle disarms itself after a while)
    takeoff = page.get_by_role("button", name="Take off", exact=True)
    try:
        wait_for(takeoff.is_enabled, 60, "Take off enabled")
    except AssertionError as e:  # say why: the readiness the page showed
        raise AssertionError(f"{e}; {refusal('take-off', app.snapshot().takeoff_ready)}") from e
    click(takeoff)
    wait_result(page, "takeoff", "accepted")
    wait_for(lambda: app.snapshot().state is FlightState.HOVER, 60, "HOVER after take-off")
    # at a glance, hovering: the height above the take-off point, the time since arming; the
    # message log has the take-off (the request and the transition)
    g = _glance(page)
    wait_for(lambda: (v := g()) and v["glance-height"] != "—" and float(v["glance-height"][:-2]) > 0.5,
             20, "the height at a glance")
    v = g()
    assert float(v["glance-height"][:-2]) < 2.0 and v["glance-time"].startswith("T+"), v
    log_text = page.locator("[data-testid=message-log]").inner_text()
    assert "ARMED → TAKEOFF" in log_text and "takeoff accepted" in log_text, log_text
    # Engage terrain following: the button is enabled once the engage readiness passes (the flow
    # usable for 1 s, a valid estimate, ...; issue 14 §1)
    from playwright.sync_api import TimeoutError as PlaywrightTimeout  # chromium_missing: there

    t_end = time.monotonic() + 120.0
    engage = page.get_by_role("button", name="Engage", exact=True)
    while True:
        _wait_engage_ready(app, 90.0)
        try:
            engage.click(no_wait_after=True, timeout=15_000)
        except PlaywrightTimeout:
            # disabled again before the page enabled it (on two busy cores the flow can drop
            # out, issue 14 §6): the page follows the readiness, wait for it once more
            assert time.monotonic() < t_end, "Engage never enabled long enough to be clicked"
            continue
        txt = wait_result(page, "engage", timeout_s=60.0)
        if "accepted" in txt:
            break
        # refused: the readiness changed between the page's look and the click; the reason is
        # on the page, try again
        assert "engage refused: " in txt and time.monotonic() < t_end, txt
    assert any(tr.new is FlightState.FOLLOWING for tr in app.fsm.transitions)
    state = page.locator("[data-testid=state]")
    if app.snapshot().state is FlightState.FOLLOWING:
        wait_for(
            lambda: state.inner_text() == "FOLLOWING" or app.fsm.state is not FlightState.FOLLOWING,
            20,
            "FOLLOWING in the page",
        )
    # at a glance in flight: the clearance beside the height, a number now (engage needs it valid)
    g = _glance(page)
    wait_for(lambda: (v := g()) and v["glance-d"] != "—", 20, "the clearance at a glance")
    assert 0.3 < float(g()["glance-d"][:-2]) < 3.0, g()
    # and the command streamed since engage (after a GUIDED take-off the hover streams none): the
    # thrust and tilt are numbers
    wait_for(lambda: (v := g()) and v["glance-thrust"] != "—", 20, "the commanded thrust at a glance")
    v = g()
    assert re.fullmatch(r"\d+\.\d N", v["glance-thrust"]) and re.fullmatch(r"\d+\.\d°", v["glance-tilt"]), v
    # the d plot is live
    img0 = _d_plot_image(page)
    wait_for(lambda: _d_plot_image(page) != img0, 10, "the d plot to change")
    time.sleep(2.0)
    screenshot(page, "following")
    # Abort: one click, no confirmation, the vehicle lands
    click(page.get_by_role("button", name="ABORT → LAND"))
    wait_for(lambda: app.snapshot().vehicle_mode is FlightMode.LAND, 20, "the vehicle in LAND")
    mode = page.locator("[data-testid=vehicle-mode]")
    wait_for(lambda: mode.inner_text() == "LAND", 20, "LAND in the page")
    assert page.get_by_role("button", name="Confirm arm").count() == 0
    screenshot(page, "aborted_land")


def test_page_of_another_origin_cannot_open_the_websocket(dash, browser):
    """A page from another origin in the operator's browser (here another local port: the same
    site, so even the session cookie goes along) is refused at the upgrade: no tab appears."""

    class Page(http.server.BaseHTTPRequestHandler):
        def do_GET(self) -> None:  # noqa: N802 (http.server's name)
            body = b"<html><body>elsewhere</body></html>"
            self.send_response(200)
            self.send_header("Content-Type", "text/html")
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, *_: object) -> None:
            pass

    srv = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Page)
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    page = browser.ctx.new_page()
    try:
        page.goto(f"http://127.0.0.1:{srv.server_address[1]}/")
        tabs, refused = len(dash.tabs), dash.gate_stats.refused
        outcome = page.evaluate(
            """([url, proto]) => new Promise(done => {
                const ws = new WebSocket(url, [proto]);
                ws.onopen = () => { done("open"); ws.close(); };
                ws.onerror = () => done("error");
                setTimeout(() => done("timeout"), 20000);
            })""",
            [f"ws://127.0.0.1:{dash.port}/", f"viser-v{viser.__version__}"],
        )
        assert outcome == "error"
        assert dash.gate_stats.refused == refused + 1 and "Origin" in dash.gate_stats.last_refusal
        assert len(dash.tabs) == tabs
    finally:
        page.close()
        srv.shutdown()
        srv.server_close()
