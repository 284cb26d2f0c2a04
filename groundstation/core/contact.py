"""Ground contact while flying (issue 12 §5): pure detection from what the link reports.

A vehicle that comes to rest on the terrain while the ground station keeps commanding is invisible
to the flow estimate (the clearance estimate can stay "valid" and wrong) but not to the vehicle's own
sensors. Three cues, each with its persistence window; the first that has held long enough is the
contact, and any that holds now is a *suspicion* (the flight application freezes the integrators of
the law and of the hover-thrust estimate on it, so nothing winds up against the ground):

- ``LANDED_STATE``: the autopilot's land detector reports ON_GROUND;
- ``SUPPORTED``: the target asks for a downward acceleration (thrust below the weight) of at least
  ``a_unmet_mps2`` that does not happen: no vertical speed, no acceleration: something carries it;
- ``STALLED``: stopped while commanded to move: following at |v*| for a while but the speed along
  the ground is a fraction of it, with no vertical speed and no acceleration.

Only the vertical part of the commanded acceleration is compared: a horizontal demand that does not
show is the integrator balancing drag or wind, in the air as much as on the ground.

The acceleration measured is ``a_ned = R_ned_frd f_frd + g e3`` (the specific force of the IMU, bias
removed); the one commanded is ``a_cmd_ned = g e3 − (T / m) R_d e3`` from the last target (thrust
``T`` along −body z of the desired attitude ``R_d``). Both are low-passed with ``filter_tau_s``.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from groundstation.core.frames import E3, GRAVITY_MPS2, quat_to_rot
from groundstation.core.types import AttitudeCommand, LandedState, as_vector

Arr = NDArray[np.float64]


class ContactCue(enum.Enum):
    LANDED_STATE = "landed_state"
    SUPPORTED = "supported"
    STALLED = "stalled"


@dataclass(frozen=True, slots=True)
class ContactParams:
    v_rest_mps: float = 0.12
    """vertical speed below this: not moving vertically"""
    a_rest_mps2: float = 0.6
    """measured acceleration (norm, low-passed) below this: not accelerating"""
    a_unmet_mps2: float = 0.5
    """a commanded downward acceleration this large that does not happen is the ground's support
    (5 % of the weight: above the hover-thrust estimate's error once learnt)"""
    stall_speed_ratio: float = 0.3
    """stalled: ground speed below this fraction of the commanded |v*|"""
    min_demand_speed_mps: float = 0.1
    """below this commanded speed the stall cue is off (hovering is not a stall)"""
    demand_settle_s: float = 2.0
    """the stall cue waits this long after a speed is first commanded (the vehicle accelerating)"""
    command_settle_s: float = 2.0
    """the support cue waits this long after the targets start (the hover-thrust estimate that maps
    newtons to throttle learns in that time: before, its error looks like an unmet demand)"""
    landed_persist_s: float = 0.2
    supported_persist_s: float = 0.3
    stalled_persist_s: float = 0.6
    filter_tau_s: float = 0.15

    def __post_init__(self) -> None:
        for name in ("v_rest_mps", "a_rest_mps2", "a_unmet_mps2", "stall_speed_ratio", "filter_tau_s"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"ContactParams.{name} must be > 0, got {getattr(self, name)!r}")
        for name in ("landed_persist_s", "supported_persist_s", "stalled_persist_s", "demand_settle_s",
                     "command_settle_s", "min_demand_speed_mps"):
            if not getattr(self, name) >= 0.0:
                raise ValueError(f"ContactParams.{name} must be >= 0, got {getattr(self, name)!r}")


@dataclass(frozen=True, slots=True, eq=False)
class ContactInputs:
    t_s: float
    landed: LandedState | None
    """the autopilot's land detector, None when not reported (or stale)"""
    v_ned: Arr | None
    """(3,) velocity, NED, m/s (None before the first sample)"""
    accel_ned: Arr | None
    """(3,) measured acceleration a = R f + g e3, NED, m/s² (None before the first IMU sample)"""
    accel_cmd_ned: Arr | None
    """(3,) acceleration the last target asks for (:func:`commanded_accel_ned`), None when not
    commanding"""
    demand_speed_mps: float = 0.0
    """speed commanded along the ground (|v*| while following, else 0)"""

    def __post_init__(self) -> None:
        if not math.isfinite(self.t_s) or not math.isfinite(self.demand_speed_mps):
            raise ValueError("ContactInputs: non-finite time or speed")
        for name in ("v_ned", "accel_ned", "accel_cmd_ned"):
            if getattr(self, name) is not None:
                object.__setattr__(self, name, as_vector(name, getattr(self, name), (3,)))


@dataclass(frozen=True, slots=True, eq=False)
class ContactState:
    t_s: float | None = None
    a_f_ned: Arr | None = None
    """low-passed measured acceleration"""
    a_cmd_f_ned: Arr | None = None
    """low-passed commanded acceleration"""
    since_s: tuple[float | None, float | None, float | None] = (None, None, None)
    """onset of each cue (LANDED_STATE, SUPPORTED, STALLED), None when it does not hold"""
    demand_since_s: float | None = None
    command_since_s: float | None = None
    """since when targets have been commanded without a break"""


@dataclass(frozen=True, slots=True)
class ContactVerdict:
    suspected: bool
    """some cue holds now: freeze the integrators"""
    contact: bool
    """a cue has held for its persistence window"""
    cue: ContactCue | None = None
    reason: str = ""


NO_CONTACT = ContactVerdict(False, False)
_CUES = (ContactCue.LANDED_STATE, ContactCue.SUPPORTED, ContactCue.STALLED)


def commanded_accel_ned(cmd: AttitudeCommand, mass_kg: float) -> Arr:
    """``g e3 − (T/m) R_d e3``: what the target's thrust and attitude would do in free flight."""
    z_d = quat_to_rot(np.asarray(cmd.q_ned_frd, dtype=float))[:, 2]
    return GRAVITY_MPS2 * E3 - (cmd.thrust_n / mass_kg) * z_d


def _lowpass(prev: Arr | None, x: Arr | None, a: float) -> Arr | None:
    if x is None:
        return None
    if prev is None:
        return np.array(x, dtype=float)
    return prev + a * (x - prev)


def update_contact(
    s: ContactState, x: ContactInputs, p: ContactParams
) -> tuple[ContactState, ContactVerdict]:
    """Advance the detector to ``x.t_s``; the new state and the verdict now."""
    dt = 0.0 if s.t_s is None else max(0.0, x.t_s - s.t_s)
    a = 1.0 - math.exp(-dt / p.filter_tau_s) if s.t_s is not None else 1.0
    a_f = _lowpass(s.a_f_ned, x.accel_ned, a)
    a_cmd_f = _lowpass(s.a_cmd_f_ned, x.accel_cmd_ned, a) if x.accel_cmd_ned is not None else None
    demanding = x.demand_speed_mps >= p.min_demand_speed_mps
    demand_since = (s.demand_since_s if s.demand_since_s is not None else x.t_s) if demanding else None
    commanding = x.accel_cmd_ned is not None
    cmd_since = (s.command_since_s if s.command_since_s is not None else x.t_s) if commanding else None

    v = x.v_ned
    vz = float(v[2]) if v is not None else math.inf
    still_v = abs(vz) < p.v_rest_mps
    still_a = a_f is not None and float(np.linalg.norm(a_f)) < p.a_rest_mps2
    holds: list[str | None] = [None, None, None]
    if x.landed is LandedState.ON_GROUND:
        holds[0] = "the autopilot reports ON_GROUND"
    if (still_v and still_a and a_cmd_f is not None and a_f is not None and cmd_since is not None
            and x.t_s - cmd_since >= p.command_settle_s):
        unmet = float(a_cmd_f[2] - a_f[2])
        if unmet > p.a_unmet_mps2:
            holds[1] = (f"{unmet:.2f} m/s² of commanded descent does not happen "
                        f"(vertical speed {vz:+.2f} m/s): something carries the vehicle")
    if (still_v and still_a and demanding and v is not None and demand_since is not None
            and x.t_s - demand_since >= p.demand_settle_s):
        ground = float(np.hypot(v[0], v[1]))
        if ground < p.stall_speed_ratio * x.demand_speed_mps:
            holds[2] = (f"stopped while commanded to move: {ground:.2f} m/s of the "
                        f"{x.demand_speed_mps:.2f} m/s commanded")
    persist = (p.landed_persist_s, p.supported_persist_s, p.stalled_persist_s)
    since: list[float | None] = []
    verdict = NO_CONTACT
    for i, why in enumerate(holds):
        onset = (s.since_s[i] if s.since_s[i] is not None else x.t_s) if why is not None else None
        since.append(onset)
        if why is not None and onset is not None and not verdict.contact:
            held = x.t_s - onset
            if held >= persist[i]:
                verdict = ContactVerdict(True, True, _CUES[i], f"{why} for {held:.2f} s")
            elif not verdict.suspected:
                verdict = ContactVerdict(True, False, _CUES[i], why)
    new = replace(s, t_s=x.t_s, a_f_ned=a_f, a_cmd_f_ned=a_cmd_f,
                  since_s=(since[0], since[1], since[2]), demand_since_s=demand_since,
                  command_since_s=cmd_since)
    return new, verdict
