"""A target the driver's output gate replaced is a fault: one OUTPUT_GATE failsafe event per run of
consecutive violations (the loop logs the supervisor's failsafes)."""

from __future__ import annotations

from groundstation.config import load_config
from groundstation.core.safety import FailsafeKind
from groundstation.flight.fsm import Fsm
from groundstation.flight.supervisor import Supervisor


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
