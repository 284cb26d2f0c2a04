"""Every cell of the failsafe matrix (groundstation/flight/policy.py) on the supervisor: the state
reached by either take-off method, the fault observed, the reaction carried out (issue 12 §5)."""

from __future__ import annotations

from pathlib import Path

import pytest

from groundstation.config import load_config
from groundstation.core.safety import FailsafeKind
from groundstation.core.types import FlightMode
from groundstation.flight.fsm import FlightState, Fsm
from groundstation.flight.policy import FAULTS, MATRIX, Phase, Reaction, markdown_table, reaction
from groundstation.flight.requests import Request, RequestKind
from groundstation.flight.supervisor import Supervisor
from groundstation.flight.types import ActionKind, CommandMode
from tests.flight.test_supervisor import Vehicle, obs

ROOT = Path(__file__).resolve().parents[2]
DT = 0.04


def _fly_to(phase: Phase):
    """A supervisor (fallback ALT_HOLD, so that LAND and the fallback differ) in ``phase``; returns
    (cfg, fsm, vehicle, supervisor, t, the observation fields that keep it there)."""
    method = "thrust_ramp" if phase is Phase.TAKEOFF_RAMP else "guided"
    cfg = load_config(None, [f"flight.takeoff_method={method}", "failsafe.fallback_mode=alt_hold"])
    fsm = Fsm(0.0)
    veh = Vehicle()
    sup = Supervisor(cfg, fsm)
    veh.sup = sup
    t = 0.0
    for _ in range(3):
        sup.step(obs(veh, t))
        t += 0.1
    assert sup.request(Request(RequestKind.ARM), obs(veh, t)).accepted
    for _ in range(5):
        sup.step(obs(veh, t))
        veh.settle(t)
        t += 0.1
    assert sup.request(Request(RequestKind.TAKEOFF), obs(veh, t)).accepted
    veh.settle(t)
    keep: dict[str, float] = {"height_m": 0.3}
    sup.step(obs(veh, t, **keep))
    assert fsm.state is FlightState.TAKEOFF
    if phase in (Phase.TAKEOFF_GUIDED, Phase.TAKEOFF_RAMP):
        return cfg, fsm, veh, sup, t + DT, keep
    keep = {"height_m": 1.0}
    t += DT
    sup.step(obs(veh, t, **keep))
    assert fsm.state is FlightState.HOVER
    for _ in range(10):  # past the flow check's grace at the start of HOVER
        t += DT
        sup.step(obs(veh, t, **keep))
    if phase is Phase.HOVER:
        return cfg, fsm, veh, sup, t + DT, keep
    if phase is Phase.LANDING:
        assert sup.request(Request(RequestKind.LAND), obs(veh, t, **keep)).accepted
        veh.settle(t)
        assert fsm.state is FlightState.LANDING
        return cfg, fsm, veh, sup, t + DT, keep
    assert sup.request(Request(RequestKind.ENGAGE), obs(veh, t, **keep)).accepted
    veh.settle(t)
    t += DT
    assert sup.step(obs(veh, t, **keep)) is CommandMode.FOLLOW
    if phase is Phase.CLIMB:
        keep = dict(keep, clearance_m=0.5 * cfg.failsafe.d_min_m)
        sup.step(obs(veh, t, **keep))
        assert fsm.state is FlightState.CLIMB
    elif phase is Phase.HOLD:
        stale = cfg.failsafe.video_stale_s + 0.01
        keep = dict(keep, frame_age_s=stale, valid_flow_age_s=stale)
        sup.step(obs(veh, t, **keep))
        assert fsm.state is FlightState.HOLD
    return cfg, fsm, veh, sup, t + DT, keep


def _fault(cfg, kind: FailsafeKind) -> dict[str, float]:
    f = cfg.failsafe
    if kind is FailsafeKind.LINK_LOST:
        return {"message_age_s": f.link_lost_s + 0.1, "heartbeat_age_s": f.link_lost_s + 0.1}
    if kind is FailsafeKind.TELEMETRY_STALE:
        return {"telemetry_age_s": f.telemetry_stale_s + 0.01}
    if kind is FailsafeKind.VIDEO_STALE:
        return {"frame_age_s": f.video_stale_s + 0.01, "valid_flow_age_s": f.video_stale_s + 0.01}
    if kind is FailsafeKind.VELOCITY_LOST:
        return {"velocity_age_s": f.velocity_lost_s + 0.1}
    return {"valid_flow_age_s": f.video_stale_s + 0.01}


CELLS = [(p, k) for p in Phase for k in FAULTS]


@pytest.mark.parametrize(("phase", "kind"), CELLS, ids=[f"{p.name}-{k.value}" for p, k in CELLS])
def test_every_cell_of_the_matrix(phase, kind):
    cfg, fsm, veh, sup, t, keep = _fly_to(phase)
    state0 = fsm.state
    n_fs = len(sup.failsafes)
    veh.actions += sup.take_actions()
    veh.settle(t)
    r = reaction(phase, kind)
    fault = dict(keep, **_fault(cfg, kind))
    if phase is Phase.HOLD and kind is FailsafeKind.VELOCITY_LOST:
        # the video fault (before it in precedence) keeps the hold's own clock: the velocity's cell
        # decides once the flow is back
        fault = {"height_m": keep["height_m"], **_fault(cfg, kind)}
    mode = sup.step(obs(veh, t, **fault))
    actions = sup.take_actions()
    modes = [a.mode for a in actions if a.kind is ActionKind.SET_MODE]
    new = sup.failsafes[n_fs:]
    if r is Reaction.IGNORE:
        assert not new and fsm.state is state0 and not modes
        return
    if r is Reaction.ALARM:
        assert [f.kind for f in new] == [kind] and new[0].action == Reaction.ALARM.value and new[0].alarm
        # nothing changes: the ramp goes on, the landing is the autopilot's
        assert fsm.state is state0 and not modes
        assert mode is (CommandMode.RAMP if phase is Phase.TAKEOFF_RAMP else CommandMode.NONE)
        for k in range(1, 5):  # one event per episode, not one per iteration
            sup.step(obs(veh, t + k * DT, **fault))
        assert len(sup.failsafes) == n_fs + 1 and fsm.state is state0
        return
    if phase is Phase.HOLD and r is Reaction.HOLD:  # already holding: the hold's clock goes on
        assert not new and fsm.state is FlightState.HOLD and mode is CommandMode.HOLD_LEVEL
        t_end = fsm.since_s + cfg.failsafe.hold_s + 0.01
        assert sup.step(obs(veh, t_end, **fault)) is CommandMode.NONE
        assert [a.mode for a in sup.take_actions()] == [FlightMode.ALT_HOLD]
        return
    assert new and new[-1].kind is kind, new
    if r is Reaction.STOP:
        assert mode is CommandMode.NONE and fsm.state is FlightState.ABORTED and not modes
        for k in range(1, 4):  # nothing while the link is down
            assert sup.step(obs(veh, t + k * DT, **fault)) is CommandMode.NONE
        assert not sup.take_actions()
        sup.step(obs(veh, t + 1.0))  # back: LAND
        assert [a.mode for a in sup.take_actions()] == [FlightMode.LAND]
    elif r is Reaction.LAND:
        assert mode is CommandMode.NONE and modes == [FlightMode.LAND]
        assert fsm.state is FlightState.LANDING
    elif r is Reaction.FLOW_ONLY:
        # law (11) on flow alone, no clearance check (d unknown), LAND after flow_only_s
        assert mode is CommandMode.FOLLOW_FLOW and fsm.state is FlightState.FOLLOWING and not modes
        low = dict(fault, clearance_m=0.5 * cfg.failsafe.d_min_m)
        assert sup.step(obs(veh, t + DT, **low)) is CommandMode.FOLLOW_FLOW
        assert fsm.state is FlightState.FOLLOWING and len(sup.failsafes) == n_fs + 1
        # the velocity back: on the velocity again, said so
        assert sup.step(obs(veh, t + 2 * DT, **keep)) is CommandMode.FOLLOW
        assert sup.failsafes[-1].alarm and "velocity back" in sup.failsafes[-1].reason
        # lost again and for good: LAND once flow_only_s has passed
        t2 = t + 3 * DT
        assert sup.step(obs(veh, t2, **fault)) is CommandMode.FOLLOW_FLOW
        t_end = t2 + cfg.failsafe.flow_only_s + 0.01
        assert sup.step(obs(veh, t_end, **fault)) is CommandMode.NONE
        assert [a.mode for a in sup.take_actions()] == [FlightMode.LAND]
        assert fsm.state is FlightState.LANDING and "flow alone" in sup.failsafes[-1].reason
    elif r is Reaction.FALLBACK:
        assert mode is CommandMode.NONE and modes == [FlightMode.ALT_HOLD]  # the configured fallback
        assert fsm.state is FlightState.ABORTED
    else:
        assert r is Reaction.HOLD and fsm.state is FlightState.HOLD and not modes
        assert mode in (CommandMode.HOLD_LEVEL, CommandMode.NONE)
        if phase is Phase.FOLLOWING or phase is Phase.CLIMB:
            assert mode is CommandMode.HOLD_LEVEL
        # not back within hold_s: the fallback mode
        t_end = t + cfg.failsafe.hold_s + 0.01
        assert sup.step(obs(veh, t_end, **fault)) is CommandMode.NONE
        assert [a.mode for a in sup.take_actions()] == [FlightMode.ALT_HOLD]


@pytest.mark.parametrize("phase", [Phase.HOVER, Phase.FOLLOWING, Phase.CLIMB])
def test_hold_returns_where_it_came_from_when_the_flow_is_back(phase):
    cfg, fsm, veh, sup, t, keep = _fly_to(phase)
    sup.step(obs(veh, t, **dict(keep, **_fault(cfg, FailsafeKind.FLOW_QUALITY))))
    assert fsm.state is FlightState.HOLD
    back = {k: v for k, v in keep.items() if k != "clearance_m"}
    sup.step(obs(veh, t + 0.2, **back))
    expect = FlightState.HOVER if phase is Phase.HOVER else FlightState.FOLLOWING
    assert fsm.state is expect and not sup.take_actions()


def test_ramp_stops_at_once_on_stale_telemetry():
    """The incident of issue 12: stale telemetry during the thrust ramp went unnoticed for 30 s."""
    cfg, fsm, veh, sup, t, keep = _fly_to(Phase.TAKEOFF_RAMP)
    assert sup.step(obs(veh, t, **keep)) is CommandMode.RAMP
    stale = dict(keep, telemetry_age_s=cfg.failsafe.telemetry_stale_s + 0.01)
    assert sup.step(obs(veh, t + DT, **stale)) is CommandMode.NONE
    veh.settle(t + DT)
    assert veh.mode is FlightMode.LAND and fsm.state is FlightState.LANDING
    # and the ramp is never commanded again while the vehicle lands
    assert all(sup.step(obs(veh, t + k * DT, **stale)) is CommandMode.NONE for k in range(2, 30))


def test_hover_counts_the_flow_from_its_start():
    """The take-off's flow (the camera a few cm above the ground) is not required: at HOVER the
    flow check starts afresh, and acts once the flow stays bad video_stale_s into HOVER."""
    cfg, fsm, veh, sup, t, keep = _fly_to(Phase.TAKEOFF_GUIDED)
    stale = cfg.failsafe.video_stale_s
    bad = {"height_m": 1.0, "valid_flow_age_s": 5.0}
    sup.step(obs(veh, t, **bad))
    assert fsm.state is FlightState.HOVER
    assert sup.step(obs(veh, t + 0.5 * stale, **bad)) is CommandMode.NONE
    assert fsm.state is FlightState.HOVER
    sup.step(obs(veh, t + stale + 0.01, **bad))
    assert fsm.state is FlightState.HOLD and sup.failsafes[-1].kind is FailsafeKind.FLOW_QUALITY


def test_alarm_is_raised_again_after_its_fault_cleared():
    cfg, fsm, veh, sup, t, keep = _fly_to(Phase.LANDING)
    stale = dict(keep, **_fault(cfg, FailsafeKind.TELEMETRY_STALE))
    sup.step(obs(veh, t, **stale))
    sup.step(obs(veh, t + DT, **keep))
    sup.step(obs(veh, t + 2 * DT, **stale))
    kinds = [f.kind for f in sup.failsafes]
    assert kinds.count(FailsafeKind.TELEMETRY_STALE) == 2 and fsm.state is FlightState.LANDING


def test_matrix_is_complete_and_documented():
    assert set(MATRIX) == set(Phase)
    assert all(set(row) == set(FAULTS) for row in MATRIX.values())
    with pytest.raises(ValueError, match="no failsafe reaction"):
        reaction(Phase.HOVER, FailsafeKind.CLEARANCE_LOW)
    readme = (ROOT / "README.md").read_text()
    assert markdown_table() in readme, "README.md's 'Failsafes by state' table is out of date"
