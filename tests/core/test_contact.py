"""The ground-contact detector (core.contact) on synthetic sequences: each cue within its
persistence window, nothing in hover, descent, wind or a short dip, and bad input refused."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from groundstation.core.contact import (
    ContactCue,
    ContactInputs,
    ContactParams,
    ContactState,
    commanded_accel_ned,
    update_contact,
)
from groundstation.core.control import attitude_from_thrust_vector
from groundstation.core.frames import GRAVITY_MPS2
from groundstation.core.types import AttitudeCommand, LandedState

P = ContactParams()
DT = 0.04  # a 25 Hz loop
M = 0.85
Z = np.zeros(3)


def run(inputs_at, t_end, t0=0.0):
    """Feed ``inputs_at(t)`` from t0 to t_end; the verdicts with their times."""
    s = ContactState()
    out = []
    for k in range(int(round((t_end - t0) / DT)) + 1):
        t = t0 + k * DT
        s, v = update_contact(s, inputs_at(t), P)
        out.append((t, v))
    return out


def first(out, pred):
    return next((t for t, v in out if pred(v)), None)


def descent_cmd(a_down):
    return np.array([0.0, 0.0, a_down])


def test_resting_under_a_thrust_deficit_is_a_contact_within_its_window():
    """Thrust at 0.9 of hover (1 m/s² of commanded descent), no vertical speed, no acceleration:
    suspected at once, a contact after supported_persist_s (once the targets have settled)."""
    t_touch = 5.0

    def x(t):
        if t < t_touch:  # following level, the command met
            return ContactInputs(t, None, np.array([0.3, 0, 0]), Z, Z, 0.0)
        return ContactInputs(t, None, Z, Z, descent_cmd(0.1 * GRAVITY_MPS2), 0.0)

    out = run(x, 8.0)
    t_sus = first(out, lambda v: v.suspected)
    t_con = first(out, lambda v: v.contact)
    assert t_sus is not None and t_con is not None
    assert t_touch <= t_sus <= t_touch + 0.3  # the low-pass of the commanded acceleration
    assert t_con - t_sus == pytest.approx(P.supported_persist_s, abs=DT + 1e-9)
    v = next(v for t, v in out if v.contact)
    assert v.cue is ContactCue.SUPPORTED and "commanded descent" in v.reason
    assert all(not v.suspected for t, v in out if t < t_touch)


def test_no_contact_before_the_targets_have_settled():
    """The first seconds of commanding: a hover-thrust map still off looks like an unmet demand."""
    out = run(lambda t: ContactInputs(t, None, Z, Z, descent_cmd(1.0), 0.0),
              P.command_settle_s - 0.1)
    assert not any(v.suspected for _, v in out)


@pytest.mark.parametrize("case", ["hover", "descending", "climbing", "wind"])
def test_free_flight_is_never_a_contact(case):
    def x(t):
        if case == "hover":
            return ContactInputs(t, LandedState.IN_AIR, np.array([0, 0, 0.02]), np.array([0, 0, 0.1]),
                                 np.array([0, 0, 0.15]), 0.0)
        if case == "descending":  # the commanded descent happens
            return ContactInputs(t, None, np.array([0, 0, min(1.0 * t, 0.5)]),
                                 np.array([0, 0, 1.0 if t < 0.5 else 0.0]),
                                 np.array([0, 0, 1.0 if t < 0.5 else 0.0]), 0.0)
        if case == "climbing":
            return ContactInputs(t, None, np.array([0, 0, -0.5]), Z, np.array([0, 0, -0.2]), 0.0)
        # a head wind: the integrator asks 1 m/s² forward that drag eats; the speed is there
        return ContactInputs(t, None, np.array([0.3, 0, 0]), Z, np.array([1.0, 0, 0]), 0.3)

    out = run(x, 6.0)
    assert not any(v.suspected for _, v in out), next(v for _, v in out if v.suspected)


def test_a_dip_shorter_than_the_window_is_no_contact_and_the_window_restarts():
    def x(t):
        on = 3.0 <= t < 3.2 or 4.0 <= t < 4.2
        return ContactInputs(t, None, Z, Z, descent_cmd(1.5 if on else 0.0), 0.0)

    p = ContactParams(filter_tau_s=0.01)
    s = ContactState()
    contact = False
    for k in range(int(6.0 / DT)):
        s, v = update_contact(s, x(k * DT), p)
        contact |= v.contact
    assert not contact


def test_autopilot_on_ground_is_a_contact_after_its_window():
    out = run(lambda t: ContactInputs(t, LandedState.ON_GROUND if t >= 1.0 else LandedState.IN_AIR,
                                      np.array([0.3, 0, 0]), Z, None, 0.3), 2.0)
    t_con = first(out, lambda v: v.contact)
    assert t_con == pytest.approx(1.0 + P.landed_persist_s, abs=DT + 1e-9)
    assert next(v for _, v in out if v.contact).cue is ContactCue.LANDED_STATE


def test_stopped_while_commanded_to_move_is_a_contact():
    """Following at 0.5 m/s, the vehicle stops (level thrust: no vertical deficit): stalled."""
    t_stop = 4.0

    def x(t):
        v = np.array([0.5, 0, 0]) if t < t_stop else np.array([0.02, 0, 0.01])
        return ContactInputs(t, None, v, Z, Z, 0.5)

    out = run(x, 6.0)
    t_con = first(out, lambda v: v.contact)
    assert t_con == pytest.approx(t_stop + P.stalled_persist_s, abs=DT + 1e-9)
    assert next(v for _, v in out if v.contact).cue is ContactCue.STALLED
    # hovering (no speed commanded) with the same velocity is no stall
    out = run(lambda t: ContactInputs(t, None, np.array([0.02, 0, 0.01]), Z, Z, 0.0), 6.0)
    assert not any(v.suspected for _, v in out)


def test_commanded_acceleration_of_targets():
    mg = M * GRAVITY_MPS2
    for ratio, tilt_deg in ((1.0, 0.0), (0.9, 0.0), (1.0, 10.0)):
        u = ratio * mg * np.array([math.sin(math.radians(tilt_deg)), 0.0, math.cos(math.radians(tilt_deg))])
        q, T = attitude_from_thrust_vector(u, 0.0)
        a = commanded_accel_ned(AttitudeCommand(0.0, q, T), M)
        np.testing.assert_allclose(a, GRAVITY_MPS2 * np.array([0, 0, 1.0]) - u / M, atol=1e-9)
    # hover: nothing; 0.9 of hover: a tenth of g downwards
    q, _ = attitude_from_thrust_vector(np.array([0, 0, 0.9 * mg]), 0.3)
    assert commanded_accel_ned(AttitudeCommand(0.0, q, 0.9 * mg), M)[2] == pytest.approx(0.1 * GRAVITY_MPS2)


@settings(max_examples=60, deadline=None)
@given(a_cmd=st.tuples(st.floats(-3, 3), st.floats(-3, 3), st.floats(-3, 3)),
       noise=st.floats(0.0, 0.3), vx=st.floats(0.0, 1.0))
def test_any_met_demand_is_never_supported(a_cmd, noise, vx):
    """Whatever the target asks, if the vehicle does it (up to noise) there is no support cue."""
    a = np.array(a_cmd)
    rng = np.random.default_rng(0)
    out = run(lambda t: ContactInputs(t, None, np.array([vx, 0, 0.05]),
                                      a + rng.normal(0, noise, 3), a, 0.0), 4.0)
    assert not any(v.cue is ContactCue.SUPPORTED for _, v in out)


def test_bad_input_is_refused():
    with pytest.raises(ValueError, match="v_ned"):
        ContactInputs(0.0, None, np.array([np.nan, 0, 0]), Z, Z)
    with pytest.raises(ValueError, match="accel_ned"):
        ContactInputs(0.0, None, Z, np.zeros(2), Z)
    with pytest.raises(ValueError, match="non-finite"):
        ContactInputs(float("inf"), None, Z, Z, Z)
    with pytest.raises(ValueError, match="a_unmet_mps2"):
        ContactParams(a_unmet_mps2=0.0)
    with pytest.raises(ValueError, match="stalled_persist_s"):
        ContactParams(stalled_persist_s=-1.0)
