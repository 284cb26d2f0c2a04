"""The fault-injection campaign's quick form (issue 12 §8; the long one is
benchmarks/bench_faults.py): a real-time flight on the simulator through the UDP fault proxy with
2000 mutated frames (bit flips, truncation, wrong CRC, wrong ids, valid frames with absurd values)
and 5 % loss connects, arms and flies to a defined end, with every attitude target on the wire
within the output gate and nothing lost from the log; and a ground station killed with SIGKILL
leaves a log readable to within 1 s of the kill."""

from __future__ import annotations

import pytest

from drivers.faults.udp import ProxySpec
from groundstation.cli.sim import raise_priority
from tests.faults.campaign import Case, run_flight
from tests.faults.logfaults import kill9_once

pytestmark = pytest.mark.slow


def test_mutated_frames_and_loss_in_a_live_flight(tmp_path):
    raise_priority()  # as `groundstation sim` runs (a no-op without the privilege)
    case = Case("2000 mutated frames + loss 5 %", ProxySpec(loss=0.05, mutations=2000, mutation_rate_hz=250.0,
                                                            seed=3), start="connected")
    out = run_flight(case, follow_s=3.0, log_root=tmp_path)
    stats = out.detail["proxy"]
    assert not out.crash, out.detail.get("traceback")
    assert sum(stats["mutated"].values()) >= 1500, stats["mutated"]  # every kind, from the vehicle's frames
    assert set(stats["mutated"]) == {"bitflip", "truncate", "badcrc", "wrong_ids", "absurd"}
    assert stats["targets_invalid"] == 0, stats["invalid_examples"]
    assert stats["ground_bad_bytes"] == 0
    # it connected, passed the pre-flight checks and flew (with the mutations from the start);
    # whether it completes is the benchmark's figure: on two busy cores a fault-free real-time
    # flight ends in a flow or link failsafe too, a defined end, never an error
    assert out.detail["seen"].get("armed") is not None, out.detail
    assert out.detail["exit"] in ("completed", "failsafe", "link_lost"), out.detail["exit"]
    assert not [p for p in out.problems if "did not complete" not in p], out.problems  # no record lost


def test_kill_9_leaves_a_readable_log(tmp_path):
    res = kill9_once(tmp_path, at_s=2.0, follow_s=3.0)
    assert res["log_started"] and res["alive_at_kill"], res
    assert res["signals"] > 10 and res["gap_s"] is not None and res["gap_s"] <= 1.0, res
