"""The failsafe detection (core.safety): the link's liveness is the age of the newest valid message."""

from __future__ import annotations

from groundstation.core.safety import FailsafeKind, SafetyInputs, SafetyLimits, detect_failsafes

LIM = SafetyLimits(video_stale_s=0.3, telemetry_stale_s=0.5, link_lost_s=2.0, d_min_m=0.3,
                   lyapunov_rise_tol=0.5)


def inputs(message_age_s: float, telemetry_age_s: float = 0.02) -> SafetyInputs:
    return SafetyInputs(t_s=10.0, frame_age_s=0.04, valid_flow_age_s=0.04,
                        telemetry_age_s=telemetry_age_s, message_age_s=message_age_s,
                        clearance_m=None, lyapunov_excess=None)


def kinds(x: SafetyInputs) -> list[FailsafeKind]:
    return [k for k, _ in detect_failsafes(x, LIM)]


def test_link_lost_only_when_nothing_valid_arrived_for_link_lost_s():
    assert kinds(inputs(1.99)) == []
    assert kinds(inputs(2.0)) == []  # the limit itself is still alive
    found = detect_failsafes(inputs(2.01), LIM)
    assert [k for k, _ in found] == [FailsafeKind.LINK_LOST]
    assert "nothing from the vehicle for 2.0 s" in found[0][1]


def test_streams_stopped_with_messages_flowing_is_telemetry_stale_not_link_lost():
    assert kinds(inputs(0.9, telemetry_age_s=0.6)) == [FailsafeKind.TELEMETRY_STALE]
    assert kinds(inputs(2.5, telemetry_age_s=2.5)) == [FailsafeKind.LINK_LOST,
                                                       FailsafeKind.TELEMETRY_STALE]


def test_an_old_heartbeat_with_messages_arriving_is_heartbeat_stale_only():
    lim = SafetyLimits(0.3, 0.5, 2.0, 0.3, 0.5, heartbeat_stale_s=3.0)
    x = SafetyInputs(10.0, 0.04, 0.04, 0.02, 0.01, None, None, heartbeat_age_s=3.2)
    found = detect_failsafes(x, lim)
    assert [k for k, _ in found] == [FailsafeKind.HEARTBEAT_STALE]
    assert "mode and armed state are not seen" in found[0][1]
    assert detect_failsafes(SafetyInputs(10.0, 0.04, 0.04, 0.02, 0.01, None, None, 2.9), lim) == []
    # nothing at all: the link is lost, which says it all
    lost = SafetyInputs(10.0, 0.04, 0.04, 0.02, 2.5, None, None, heartbeat_age_s=3.2)
    assert [k for k, _ in detect_failsafes(lost, lim)] == [FailsafeKind.LINK_LOST]
