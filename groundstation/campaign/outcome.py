"""What a run's row says happened, and what the theory predicted for it.

Outcomes, in the order they are decided:

- ``error``: the run raised or timed out (``error`` is not empty);
- ``collision``: the vehicle hit the terrain before its landing began (a touch-down that tips over
  on a steep ramp during the landing is not the loop's doing: ``collision_phase`` = ``landing``
  says so, and the run is judged by what came before);
- ``failsafe``: a failsafe acted (not only an alarm was raised), or the plan ended other than
  ``completed``;
- ``oscillating``: the plan completed, but the clearance never stayed inside the ±10 % tube around
  the expected equilibrium A d* (eq. 21) to the end of the follow (the report's ``settle_time_s`` is
  empty);
- ``completed``: the plan completed and the clearance settled; its accuracy is the steady error
  ``d_final_rel_error``, (mean d over the last 10 s − A d*) / A d*.

The theory: region (23) for the tilt the window sees (with R̂t = I3, the terrain's slope) says
whether the ideal loop is stable (``completed``); every other outcome counts as unstable.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Mapping, Sequence
from typing import Any

from groundstation.core.theory import GainRegion, gain_region


class Outcome(enum.StrEnum):
    COMPLETED = "completed"
    OSCILLATING = "oscillating"
    FAILSAFE = "failsafe"
    COLLISION = "collision"
    ERROR = "error"


def classify(row: Mapping[str, Any]) -> str:
    """The :class:`Outcome` value of a result row (see the module docstring)."""
    if row.get("error"):
        return Outcome.ERROR.value
    collided = bool(row.get("collided")) or row.get("exit_reason") == "collision"
    on_landing = collided and row.get("collision_phase") == "landing"
    if collided and not on_landing:
        return Outcome.COLLISION.value
    if row.get("exit_reason") != "completed" and not (on_landing and row.get("exit_reason") == "collision"):
        return Outcome.FAILSAFE.value
    kinds = [k for k in str(row.get("failsafe_kinds") or "").split(",") if k]
    if any(not k.endswith("->alarm") for k in kinds):
        return Outcome.FAILSAFE.value
    if row.get("settle_time_s") is None or (
            isinstance(row.get("settle_time_s"), float) and math.isnan(row["settle_time_s"])):
        return Outcome.OSCILLATING.value
    return Outcome.COMPLETED.value


def region_at(theta0_deg: float, tilt_deg: float) -> GainRegion:
    """Region (23) on kD/kP for a window of half-angle θ0 tilted by α̃ (degrees)."""
    return gain_region(math.radians(theta0_deg), math.radians(tilt_deg))


def bounds_28(theta0_deg: float, slope_uncertainty_deg: float) -> GainRegion:
    """The design bounds (28): region (23) at the largest tilt the gains must tolerate (paper:
    α̃ = 14°, θ0 = 20°: 2.67 > kD/kP > 0.0073)."""
    return region_at(theta0_deg, slope_uncertainty_deg)


def theory_stable(row: Mapping[str, Any]) -> bool:
    """Whether region (23) holds for the row's kD/kP at its terrain slope."""
    return region_at(float(row["theta0_deg"]), float(row["slope_deg"])).contains(float(row["kd_over_kp"]))


def disagreements(rows: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Runs (not errors) where the simulation and region (23) disagree: stable in theory but not
    ``completed``, or outside (23) but ``completed``."""
    out = []
    for r in rows:
        if r.get("outcome") == Outcome.ERROR.value:
            continue
        th = theory_stable(r)
        sim = r.get("outcome") == Outcome.COMPLETED.value
        if th != sim:
            reg = region_at(float(r["theta0_deg"]), float(r["slope_deg"]))
            out.append({"index": r["index"], "kd_over_kp": r["kd_over_kp"], "slope_deg": r["slope_deg"],
                        "seed": r.get("seed"), "theory": "stable" if th else "unstable",
                        "outcome": r["outcome"], "region_lower": reg.lower, "region_upper": reg.upper,
                        "d_final_rel_error": r.get("d_final_rel_error")})
    return out
