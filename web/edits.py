"""The live checks of a tab's edits, as typed, before anything is sent: gains against region (23)
and the set-points, with the same checks the flight application applies (pure, no viser)."""

from __future__ import annotations

from html import escape

from groundstation.config import Config
from groundstation.flight.validation import check_gains, check_setpoints, region_for
from web.panels import GREEN, RED, badge


def region_html(cfg: Config, kp: float, kd: float, override: bool) -> str:
    """Region (23) for the edited kP, kD; ``override``: the expert box (or the configuration)."""
    c, w = cfg.control, cfg.window
    reg = region_for(c, w)
    bounds = (
        f"{reg.lower:.4g} &lt; kD/kP &lt; {reg.upper:.4g} "
        f"(slope uncertainty {c.slope_uncertainty_deg:g}°)"
    )
    invalid = check_gains(kp, kd, c, w, override=True)  # ranges only
    why = None if invalid else reg.reason(kd / kp)
    if invalid:
        text = f"{badge('invalid', RED, 'region')} {escape(invalid)}"
    elif why is None:
        text = f"{badge('region (23) satisfied', GREEN, 'region')} kD/kP = {kd / kp:.4g}"
    else:
        note = " — will be accepted: expert override" if override else ""
        text = f"{badge('region (23) violated', RED, 'region')} {escape(why)}{note}"
    return f"<div style='font-size:0.85em'>{text}<br><small>{bounds}</small></div>"


def setpoints_html(w: float, v: float) -> str:
    why = check_setpoints(w, v)
    if why is None:
        return f"<div style='font-size:0.85em'>d* = v*/ω* = {v / w:.2f} m</div>"
    return f"<div style='font-size:0.85em;color:{RED}'>{escape(why)}</div>"
