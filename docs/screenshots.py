"""Regenerate the dashboard screenshots of the README (issue 14 §7): the main states of a flight on
the built-in simulator (real sockets, real time), seen in headless Debian chromium at 1600×1000.

    PYTHONPATH=. .venv/bin/python docs/screenshots.py [--out docs/screenshots]

Writes: 1_ready.png (on the ground, the operator in control: take-off and engage disabled with the
readiness), 2_watch_only.png (a tab without the token: every control disabled, the reason beside
them), 3_lost_control.png (the banner in the tab another one took control from), 4_hover.png
(airborne: height and clearance at a glance), 5_following.png (terrain following), 6_landing.png
(after ABORT → LAND). Needs chromium (``make chromium``); takes one to three minutes.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from groundstation.config import load_scenario  # noqa: E402
from groundstation.flight.fsm import FlightState  # noqa: E402
from groundstation.flight.readiness import refusal  # noqa: E402
from tests.web.headless import Browser, chromium_missing, click, open_sim_flight, wait_for  # noqa: E402
from web import start_dashboard  # noqa: E402

TOKEN = "screenshots"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "docs" / "screenshots"))
    ap.add_argument("--scenario", default="paper-experiment")
    args = ap.parse_args()
    why = chromium_missing()
    if why:
        print(why, file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cfg = load_scenario(args.scenario)
    flight = open_sim_flight(cfg)
    dash = start_dashboard(flight.app, cfg.web, port=0, token=TOKEN)
    browser = Browser(viewport=(1600, 1000))
    app = flight.app

    def shot(page, name: str) -> None:
        time.sleep(1.0)  # one more refresh of the page
        path = out / f"{name}.png"
        page.screenshot(path=str(path))
        print(path)

    def access(page) -> str:
        return page.locator("[data-testid=access]").inner_text()

    try:
        op = browser.page(dash.login_url)
        wait_for(lambda: "IN CONTROL" in access(op), 60, "the operator tab in control")
        browser.ctx.clear_cookies()
        wait_for(lambda: app.snapshot().state is FlightState.READY, 90, "READY")
        shot(op, "1_ready")
        watch = browser.page(dash.url)
        wait_for(lambda: "WATCH ONLY" in access(watch), 60, "a watch-only tab")
        wait_for(watch.get_by_role("button", name="Arm", exact=True).is_disabled, 30, "Arm disabled")
        shot(watch, "2_watch_only")
        # the second tab takes control: the banner in the first
        field = watch.get_by_text("Operator token", exact=True).locator(
            "xpath=ancestor::div[.//input][1]//input")
        field.fill(TOKEN)
        click(watch.get_by_role("button", name="Unlock", exact=True))
        click(watch.get_by_role("button", name="Take control", exact=True))
        wait_for(lambda: op.locator("[data-testid=lost-control]").count(), 60, "the banner")
        shot(op, "3_lost_control")
        watch.close()
        click(op.get_by_role("button", name="Take control", exact=True))
        wait_for(lambda: "IN CONTROL" in access(op), 60, "control back")
        click(op.get_by_role("button", name="Arm", exact=True))
        click(op.get_by_role("button", name="Confirm arm"))
        wait_for(lambda: app.snapshot().armed, 60, "armed")
        click(op.get_by_role("button", name="Take off", exact=True))
        wait_for(lambda: app.snapshot().state is FlightState.HOVER, 90, "HOVER")
        shot(op, "4_hover")
        wait_for(lambda: refusal("engage", app.snapshot().engage_ready) is None, 90, "engage ready")
        click(op.get_by_role("button", name="Engage", exact=True))
        wait_for(lambda: app.snapshot().state is FlightState.FOLLOWING, 60, "FOLLOWING")
        time.sleep(6.0)  # some trail and plot
        shot(op, "5_following")
        click(op.get_by_role("button", name="ABORT → LAND"))
        wait_for(lambda: app.snapshot().state is FlightState.LANDING, 30, "LANDING")
        shot(op, "6_landing")
    finally:
        browser.close()
        dash.stop()
        flight.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
