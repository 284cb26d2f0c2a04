"""What the flight buttons show: take-off and engage readiness (issue 14 §1), pure.

:func:`controls_view` maps a snapshot (and the tab's expert-override box) to the disabled flag and
the hint of the Take off and Engage buttons; :func:`readiness_html` to the live list of checks shown
beside them. Both read the readiness the flight application computed for the snapshot
(:func:`groundstation.flight.readiness.engage_readiness`, ``takeoff_readiness``): the same checks
the supervisor refuses with. No viser here, so it is tested directly.
"""

from __future__ import annotations

from dataclasses import dataclass
from html import escape

from groundstation.flight.fsm import AIRBORNE
from groundstation.flight.readiness import Readiness, blocking
from groundstation.flight.snapshot import AppSnapshot
from web.panels import GREEN, GREY, RED, badge


@dataclass(frozen=True)
class ButtonView:
    disabled: bool
    hint: str
    """the tooltip: what the button does when enabled, why not when disabled"""


@dataclass(frozen=True)
class FlightButtonsView:
    takeoff: ButtonView
    engage: ButtonView


TAKEOFF_HINT = "take off to the height above (the vehicle must be armed)"
ENGAGE_HINT = "terrain following with the gains in use"
NO_SNAPSHOT = "no data from the flight application yet"


def _button(what: str, checks: Readiness, override: bool, hint: str) -> ButtonView:
    bad = blocking(checks, override)
    if not checks:
        return ButtonView(True, f"{what}: {NO_SNAPSHOT}")
    if bad:
        return ButtonView(True, f"{what} not ready: " + "; ".join(c.text() for c in bad))
    return ButtonView(False, hint)


def controls_view(s: AppSnapshot | None, override: bool = False) -> FlightButtonsView:
    """Disabled flags and hints of Take off and Engage for this snapshot; ``override``: the tab's
    "allow outside (23)" box (it passes the region check only, as it does on the server)."""
    if s is None:
        return FlightButtonsView(ButtonView(True, f"take-off: {NO_SNAPSHOT}"),
                                 ButtonView(True, f"engage: {NO_SNAPSHOT}"))
    return FlightButtonsView(
        _button("take-off", s.takeoff_ready, False, TAKEOFF_HINT),
        _button("engage", s.engage_ready, override, ENGAGE_HINT),
    )


def _head(title: str, test_id: str, checks: Readiness) -> str:
    bad = blocking(checks)
    if checks and not bad:
        return badge(f"{title}: ready", GREEN, test_id)
    return badge(f"{title}: not ready", RED if checks else GREY, test_id)


def _list(title: str, test_id: str, checks: Readiness) -> str:
    items = "".join(
        f"<li style='color:{GREEN if c.ok else RED}'>{'✓' if c.ok else '✗'} "
        f"<b>{escape(c.name.value)}</b> {escape(c.reason)}</li>"
        for c in checks
    )
    return (f"<div>{_head(title, test_id, checks)}<ul data-testid='{test_id}-checks' "
            f"style='font-size:0.8em;margin:2px 0 4px 0;padding-left:4px;list-style:none'>"
            f"{items}</ul></div>")


def _line(title: str, test_id: str, checks: Readiness) -> str:
    bad = blocking(checks)
    why = f" <small>{escape(bad[0].text())}</small>" if bad else ""
    return f"<div>{_head(title, test_id, checks)}{why}</div>"


def readiness_html(s: AppSnapshot | None) -> str:
    """The live readiness: every check of the next step in full (take-off on the ground, engage
    once airborne), the other one in a line with its first blocking reason."""
    if s is None:
        return f"<div style='color:{GREY}'>{NO_SNAPSHOT}</div>"
    if s.state in AIRBORNE:
        return (_list("engage", "ready-engage", s.engage_ready)
                + _line("take off", "ready-takeoff", s.takeoff_ready))
    return (_list("take off", "ready-takeoff", s.takeoff_ready)
            + _line("engage", "ready-engage", s.engage_ready))
