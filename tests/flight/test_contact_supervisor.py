"""The contact failsafe in the state machine (synthetic observations): once per contact, then the
configured action (climb straight up, then hover; or LAND and the vehicle's disarm), never resuming
the follow on a clearance estimate the contact has shown wrong."""

from __future__ import annotations

import pytest

from groundstation.config import ConfigError, load_config
from groundstation.core.contact import ContactCue, ContactVerdict
from groundstation.core.safety import FailsafeKind
from groundstation.core.types import FlightMode
from groundstation.flight.fsm import FlightState, Fsm
from groundstation.flight.supervisor import Supervisor
from groundstation.flight.types import CommandMode
from tests.flight.test_supervisor import Vehicle, fly_to_following, obs

ON = ContactVerdict(True, True, ContactCue.SUPPORTED, "0.9 m/s² of commanded descent does not happen")
SUSPECTED = ContactVerdict(True, False, ContactCue.SUPPORTED, "0.9 m/s² of commanded descent")
OFF = ContactVerdict(False, False)


def _rig(*overrides):
    cfg = load_config(None, list(overrides))
    fsm = Fsm(0.0)
    veh = Vehicle()
    sup = Supervisor(cfg, fsm)
    veh.sup = sup
    return cfg, fsm, veh, sup


def _contacts(sup):
    return [f for f in sup.failsafes if f.kind is FailsafeKind.CONTACT]


def test_contact_climbs_straight_up_then_hovers_and_does_not_resume_following():
    cfg, fsm, veh, sup = _rig()
    t = fly_to_following(cfg, fsm, veh, sup)
    assert sup.step(obs(veh, t, contact=SUSPECTED)) is CommandMode.FOLLOW  # a suspicion only
    assert _contacts(sup) == []
    t += 0.04
    assert sup.step(obs(veh, t, contact=ON)) is CommandMode.CLIMB_LEVEL
    assert fsm.state is FlightState.CLIMB and sup.engaged_at_s is None
    (ev,) = _contacts(sup)
    assert "climb" in ev.action and "commanded descent" in ev.reason
    t_climb = t
    while t < t_climb + cfg.failsafe.contact_climb_s - 0.05:
        t += 0.04
        # still on the ground at first, a good clearance estimate later: the climb goes on
        v = ON if t < t_climb + 0.5 else OFF
        assert sup.step(obs(veh, t, contact=v, clearance_m=2.0)) is CommandMode.CLIMB_LEVEL
    assert len(_contacts(sup)) == 1
    t = t_climb + cfg.failsafe.contact_climb_s + 0.01
    assert sup.step(obs(veh, t, contact=OFF, clearance_m=2.0)) is CommandMode.HOLD_LEVEL
    assert fsm.state is FlightState.HOVER
    assert "off the ground contact" in fsm.transitions[-1].reason


def test_still_on_the_ground_after_the_climb_lands():
    cfg, fsm, veh, sup = _rig("failsafe.contact_climb_s=1.0")
    t = fly_to_following(cfg, fsm, veh, sup)
    sup.step(obs(veh, t, contact=ON))
    t += 1.05
    assert sup.step(obs(veh, t, contact=ON)) is CommandMode.NONE
    veh.settle(t)
    assert fsm.state is FlightState.LANDING and veh.mode is FlightMode.LAND
    assert "still on the ground" in fsm.transitions[-1].reason


def test_contact_action_land_hands_over_to_land_and_ends_disarmed():
    cfg, fsm, veh, sup = _rig("failsafe.contact_action=land")
    t = fly_to_following(cfg, fsm, veh, sup)
    assert sup.step(obs(veh, t, contact=ON)) is CommandMode.NONE
    veh.settle(t)
    assert fsm.state is FlightState.LANDING and veh.mode is FlightMode.LAND
    (ev,) = _contacts(sup)
    assert "LAND" in ev.action
    sup.step(obs(veh, t + 0.5, contact=ON))  # landing: not a new contact
    assert len(_contacts(sup)) == 1
    veh.armed = False  # the autopilot disarms once landed
    sup.step(obs(veh, t + 3.0, contact=ON))
    assert fsm.state is FlightState.DISARMED


def test_contact_in_hover_and_hold_but_not_on_the_way_up_or_down():
    cfg, fsm, veh, sup = _rig()
    t = fly_to_following(cfg, fsm, veh, sup)
    # video lost: HOLD; a contact there climbs too
    assert sup.step(obs(veh, t, valid_flow_age_s=1.0, frame_age_s=1.0)) is CommandMode.HOLD_LEVEL
    assert fsm.state is FlightState.HOLD
    assert sup.step(obs(veh, t + 0.04, valid_flow_age_s=1.0, frame_age_s=1.0, contact=ON)) \
        is CommandMode.CLIMB_LEVEL
    # on the ground before take-off and while landing the land detector says ON_GROUND: no failsafe
    cfg, fsm, veh, sup = _rig()
    t = 0.0
    for _ in range(3):
        sup.step(obs(veh, t, contact=ON))
        t += 0.1
    assert fsm.state is FlightState.READY and _contacts(sup) == []


def test_contact_action_config_is_validated():
    assert load_config(None, []).failsafe.contact_action.value == "climb"
    with pytest.raises(ConfigError, match="failsafe.contact_action") as e:
        load_config(None, ["failsafe.contact_action=hover"])
    assert "climb" in str(e.value) and "land" in str(e.value)
    with pytest.raises(ConfigError, match="failsafe.contact_climb_s"):
        load_config(None, ["failsafe.contact_climb_s=0"])
