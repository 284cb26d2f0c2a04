"""A target the driver's output gate replaced is a fault: one OUTPUT_GATE failsafe event per run of
consecutive violations (the loop logs the supervisor's failsafes). And arbitrary estimates and
velocities through the real commander give commands that pass the gate (the law's limits and the
gate's are the same ones)."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from groundstation.config import load_config
from groundstation.core.estimator import make_estimate
from groundstation.core.gate import check_target
from groundstation.core.safety import FailsafeKind
from groundstation.core.terrain_filter import FilterParams, FilterState
from groundstation.flight.command import Commander, CommandInputs
from groundstation.flight.fsm import Fsm
from groundstation.flight.records import Setpoints
from groundstation.flight.supervisor import Supervisor
from groundstation.flight.types import CommandMode


def test_gate_violations_raise_one_fault_per_run():
    sup = Supervisor(load_config(None, []), Fsm(0.0))
    sup.on_gate_violation(1.0, ())
    assert sup.failsafes == []
    sup.on_gate_violation(1.1, ("q_norm",))
    sup.on_gate_violation(1.2, ("q_norm", "thrust_range"))
    (ev,) = sup.failsafes
    assert ev.kind is FailsafeKind.OUTPUT_GATE and ev.t_s == 1.1 and "q_norm" in ev.reason
    assert "safe hold" in ev.action
    sup.on_gate_violation(1.3, ())
    sup.on_gate_violation(1.4, ("tilt",))
    assert [e.kind for e in sup.failsafes] == [FailsafeKind.OUTPUT_GATE] * 2
    assert "tilt" in sup.failsafes[-1].reason


# --- arbitrary estimates through the real commander: what it computes always passes the gate -------

CFG = load_config(None, [])
big = st.floats(-1e6, 1e6)


@settings(max_examples=300, deadline=None)
@given(rho=st.floats(1.0 / 200.0, 20.0), v=st.tuples(big, big, big),
       g=st.tuples(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0)), v_filt=st.tuples(big, big, big),
       yaw=st.floats(-math.pi, math.pi),
       mode=st.sampled_from([CommandMode.FOLLOW, CommandMode.HOLD_LEVEL, CommandMode.CLIMB,
                             CommandMode.RAMP]))
def test_arbitrary_estimates_give_commands_that_pass_the_gate(rho, v, g, v_filt, yaw, mode):
    x = np.array([rho, *v, *g])
    s = FilterState(t_s=1.0, x=x, P=np.eye(6) * 0.01, rho_ready=True, t_last_flow_s=1.0,
                    t_last_velocity_s=1.0)
    est = make_estimate(s, np.array([1.0, 0.0, 0.0]), FilterParams(), 0.5)
    c = Commander(CFG)
    c.yaw_hold_rad = yaw
    c.enter(mode)
    cc = CFG.control
    cmd = c.command(CommandInputs(1.0, mode, est, np.array(v_filt),
                                  Setpoints(cc.kp, cc.kd, cc.omega_star, cc.v_star_mps)))
    assert cmd is not None
    assert check_target(cmd.q_ned_frd, cmd.thrust_n, c.limits) == ()
