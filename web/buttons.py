"""Which of a tab's controls may be pressed now, and why not (issue 14 §4), pure.

:func:`buttons_view` maps a snapshot, the tab's access and its expert-override box to a
:class:`~web.readiness.ButtonView` (disabled flag and tooltip) per control. The state rules are the
flight application's own: :func:`groundstation.flight.operator.decide` (pure) is asked what it
would answer, and Take off / Engage follow their readiness (:func:`web.readiness.controls_view`).
The server checks every click again; this is only what the page shows before the click.

ABORT → LAND stays enabled in every unlocked tab whatever the state: a page a moment behind the
vehicle must never keep the operator from landing it (the server answers "nothing to abort" on
the ground).
"""

from __future__ import annotations

import enum
from html import escape

from groundstation.flight.operator import decide
from groundstation.flight.records import Setpoints
from groundstation.flight.requests import Request, RequestKind
from groundstation.flight.snapshot import AppSnapshot
from web.readiness import NO_SNAPSHOT, ButtonView, controls_view


class Access(enum.Enum):
    WATCH = "watch"
    """no token shown: nothing may be pressed but Unlock"""
    UNLOCKED = "unlocked"
    """unlocked, another tab (or none) in control: Abort and Take control"""
    CONTROL = "control"


WATCH_HINT = "watch-only: enter the operator token (Access) to unlock this tab"

HINTS = {
    "arm": "arm the vehicle (asks for confirmation)",
    "disarm": "stop the motors (asks for confirmation; airborne only with Force)",
    "disengage": "stop terrain following and hold level (hover)",
    "apply_sp": "send ω* and v* (checked as typed, below)",
    "apply_gains": "send kP and kD (region (23) checked as typed, below)",
    "abort": "one click, no confirmation: the vehicle lands (any unlocked tab)",
    "take": "take control of the vehicle from this tab",
    "excite": "a few degrees of roll in the hover until the video latency is measured",
}

CONTROLS = ("arm", "disarm", "takeoff", "excite", "engage", "disengage", "apply_sp", "apply_gains")
"""the controls that need control of the vehicle (besides Abort and Take control)"""


def _decided(s: AppSnapshot, kind: RequestKind, hint: str) -> ButtonView:
    if s.cfg is None:
        return ButtonView(True, NO_SNAPSHOT)
    sp = Setpoints(s.kp, s.kd, s.omega_star, s.v_star_mps)
    d = decide(Request(kind), s.state, s.observations, sp, s.cfg)
    return ButtonView(False, hint) if d.result.accepted else ButtonView(True, d.result.reason)


def buttons_view(s: AppSnapshot | None, access: Access, controller: int | None = None,
                 override: bool = False) -> dict[str, ButtonView]:
    """Every control of a tab: name → disabled and hint. ``controller``: the tab in control."""
    if access is Access.WATCH:
        out = {k: ButtonView(True, WATCH_HINT) for k in (*CONTROLS, "abort", "take")}
        return out
    out = {"abort": ButtonView(False, HINTS["abort"]), "take": ButtonView(False, HINTS["take"])}
    if access is Access.UNLOCKED:
        who = "nobody has control" if controller is None else f"tab #{controller} has control"
        why = f"{who}: press 'Take control' first"
        out.update({k: ButtonView(True, why) for k in CONTROLS})
        return out
    if s is None:
        out.update({k: ButtonView(True, NO_SNAPSHOT) for k in CONTROLS})
        return out
    flight = controls_view(s, override)
    out["takeoff"], out["engage"] = flight.takeoff, flight.engage
    out["arm"] = _decided(s, RequestKind.ARM, HINTS["arm"])
    out["disarm"] = (ButtonView(False, HINTS["disarm"]) if s.armed
                     else ButtonView(True, "the vehicle is not armed"))
    out["disengage"] = _decided(s, RequestKind.DISENGAGE, HINTS["disengage"])
    out["excite"] = _decided(s, RequestKind.EXCITE, HINTS["excite"])
    out["apply_sp"] = ButtonView(False, HINTS["apply_sp"])
    out["apply_gains"] = ButtonView(False, HINTS["apply_gains"])
    return out


LABELS = {"arm": "Arm", "disarm": "Disarm", "takeoff": "Take off", "excite": "Measure latency",
          "engage": "Engage",
          "disengage": "Disengage", "apply_sp": "Apply set-points", "apply_gains": "Apply gains",
          "abort": "ABORT", "take": "Take control"}


def reasons_html(views: dict[str, ButtonView], names: tuple[str, ...], test_id: str) -> str:
    """The reasons of the disabled ones among ``names``, visible beside them (viser 1.1.1 shows no
    tooltip on a button: its ``hint`` is not rendered). One line when they share one reason."""
    off = [(n, views[n].hint) for n in names if n in views and views[n].disabled]
    if not off:
        return ""
    style = "font-size:0.8em;color:#868e96;margin:0 0 4px 0"
    if len({why for _, why in off}) == 1:
        which = "all controls" if len(off) == len(names) else ", ".join(LABELS[n] for n, _ in off)
        return (f"<div data-testid='{test_id}' style='{style}'>disabled ({escape(which)}): "
                f"{escape(off[0][1])}</div>")
    items = "".join(f"<li><b>{LABELS[n]}</b>: {escape(why)}</li>" for n, why in off)
    return (f"<div data-testid='{test_id}' style='{style}'>disabled:<ul style='margin:0;"
            f"padding-left:14px'>{items}</ul></div>")
