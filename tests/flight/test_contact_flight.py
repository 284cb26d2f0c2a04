"""Closed loop (lockstep built-in simulator): the vehicle is driven onto the ground while following,
as in the SITL run of issue 12 §5 (at rest, thrust at 0.9 of hover, the clearance estimate "valid"),
and the contact failsafe detects it within 1 s of the simulator's touchdown, holds the integrators,
and climbs away.

How it gets there: a tall landing gear (the camera 0.5 m above the feet, so the flow stays
measurable down to the ground) and |v*| lowered from 0.3 to 0.1 m/s at constant ω*: d* goes from
1 m to 0.33 m, below the gear, and the law flies gently into the terrain. The test changes the
set-points behind the supervisor's back (an operator change would restart the Lyapunov monitor),
so the monitor's grace period is lengthened.
"""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from groundstation.cli.session import close_run, start_sim_flight
from groundstation.config import load_scenario
from groundstation.core.frames import quat_to_rot
from groundstation.core.safety import FailsafeKind
from groundstation.flight.fsm import FlightState

pytestmark = pytest.mark.slow

GEAR_M = 0.5
T_RAMP_S, RAMP_S = 9.0, 4.0  # the v* ramp (world time), following from about 7.8 s


def test_driven_into_the_ground_while_following_contact_detected_and_climbs_away():
    cfg = load_scenario("flat", [f"sim.vehicle.gear_height_m={GEAR_M}", "flight.follow_time_s=20",
                                 "failsafe.lyapunov_grace_s=120"])
    run, sim = start_sim_flight(cfg, lockstep=True)
    world = sim.world
    ticks: list[tuple[float, str, bool, float | None, float, float, bool]] = []

    def tick(app):
        t = world.t_s
        sup = app.supervisor
        if t >= T_RAMP_S and sup.engaged_at_s is not None:
            d_star = max(1.0 / 3.0, 1.0 - (2.0 / 3.0) * (t - T_RAMP_S) / RAMP_S)
            sup.setpoints = replace(sup.setpoints, v_star_mps=0.3 * d_star)
        cmd = app.current.command
        tilt = None
        if cmd is not None and cmd.t_s >= app.clock.now() - 1e-9:  # sent this iteration
            tilt = math.degrees(math.acos(min(1.0, float(quat_to_rot(cmd.q_ned_frd)[2, 2]))))
        truth = world.truth
        ticks.append((t, app.fsm.state.value, app.pipeline.contact_verdict.suspected, tilt,
                      app.pipeline.commander.controller.state.int_x, truth.clearance_m, truth.on_ground))

    run.on_tick = tick
    try:
        run.run_lockstep(18.8)
        rep = run.report()
        t0 = run.app.clock.now() - world.t_s  # ground clock − world clock
        sup = run.app.supervisor
        fsm = run.app.fsm
    finally:
        close_run(run, sim)

    # the simulator's touchdown while following
    t_engage = next(tr.t_s for tr in fsm.transitions if tr.new is FlightState.FOLLOWING) - t0
    touchdowns = [t for t in world.touchdowns_s if t > t_engage]
    assert touchdowns, world.touchdowns_s
    t_td = touchdowns[0]
    assert world.collision is None

    # detected within 1 s of it, and nothing suspected in flight before it
    contacts = [f for f in sup.failsafes if f.kind is FailsafeKind.CONTACT]
    assert len(contacts) == 1, sup.failsafes
    t_det = contacts[0].t_s - t0
    assert 0.0 < t_det - t_td <= 1.0, (t_td, t_det)
    print(f"touchdown at {t_td:.3f} s, contact detected {t_det - t_td:.3f} s later")
    assert [f["kind"] for f in rep["failsafes"]] == ["contact"]
    airborne = [x for x in ticks if x[1] in ("HOVER", "FOLLOWING") and x[0] < t_td]
    assert len(airborne) > 100 and not any(x[2] for x in airborne)

    # no wind-up: the integrators held from the first suspicion, the tilt bounded after detection
    t_sus = next(x[0] for x in ticks if x[2] and x[0] >= t_td)
    ints = [x[4] for x in ticks if t_sus <= x[0] <= t_det]
    assert ints and max(ints) - min(ints) < 1e-12
    tilts = [x[3] for x in ticks if x[0] >= t_det and x[3] is not None]
    assert len(tilts) > 20 and max(tilts) < 5.0, max(tilts)

    # the action: straight up for contact_climb_s, then holding level (where the scripted plan
    # lands); off the ground from shortly after the detection
    trs = fsm.transitions
    i = next(k for k, tr in enumerate(trs) if tr.new is FlightState.CLIMB)
    assert trs[i - 1].new is FlightState.FOLLOWING and "ground contact" in trs[i].reason
    assert trs[i + 1].new is FlightState.HOVER and "off the ground contact" in trs[i + 1].reason
    t_hover = trs[i + 1].t_s - t0
    assert t_hover - t_det == pytest.approx(cfg.failsafe.contact_climb_s, abs=0.1)
    climb = [x for x in ticks if t_det + 1.0 <= x[0] <= t_hover]
    assert climb and not any(x[6] for x in climb)
    # 0.5 m/s for 3 s, minus the lift-off: of the velocity flown, the de-biased one, whose
    # vertical bias estimate (a few cm/s here) takes up to ~0.1 m of the 1.5 m
    assert climb[-1][5] > GEAR_M + 0.9, climb[-1][5]
