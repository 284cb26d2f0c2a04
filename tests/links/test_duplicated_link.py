"""Every datagram twice, both ways (the fault proxy of the campaign, issue 12 §8): the pre-flight
parameter set-up still ends with the values it set. A duplicated answer to the read before a
PARAM_SET, with the old value, was taken as the vehicle's answer to the set: GUID_OPTIONS = 0, so
the pre-flight checks failed (and a stale ATC_ANGLE_BOOST would have mapped thrust wrongly)."""

from __future__ import annotations

import time
from typing import Any

from drivers.clock import MonotonicClock
from drivers.faults.udp import FaultProxy, ProxySpec
from drivers.mavlink import ArduPilotLink
from tests.links.rig import make_rig


def test_parameter_setup_through_duplicated_datagrams():
    rig = make_rig("ardupilot")
    proxy = FaultProxy(("127.0.0.1", rig.transport.local_port), ProxySpec(duplicate=1.0)).start()
    link = ArduPilotLink(proxy.url, MonotonicClock(), rig.cfg.link)
    try:
        link.connect(10.0)
        setup = link.params.prepare_attitude_control(10.0)
        assert setup.thrust_is_thrust and setup.options_raw == 8, setup
        assert not setup.angle_boost, setup  # set to 0, and the driver knows it
        assert rig.emu.params.get("GUID_OPTIONS") == 8.0 and rig.emu.params.get("ATC_ANGLE_BOOST") == 0.0
        assert proxy.stats.duplicated > 10
    finally:
        link.close()
        proxy.stop()
        rig.runner.stop()


def _through_proxy(spec: ProxySpec, seconds: float, sample: Any = None) -> tuple[Any, Any, Any]:
    """Connect through the fault proxy, ask for the rates, then poll for ``seconds`` (calling
    ``sample(link)`` every 20 ms); the link's last health, the proxy's stats and the emulator."""
    rig = make_rig("ardupilot")
    proxy = FaultProxy(("127.0.0.1", rig.transport.local_port), spec).start()
    link = ArduPilotLink(proxy.url, MonotonicClock(), rig.cfg.link)
    try:
        link.connect(10.0)
        link.request_rates(rig.cfg.link.rates_hz())
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            link.poll()
            if sample is not None:
                sample(link)
            time.sleep(0.02)
        return link.health(), proxy.stats, rig.emu
    finally:
        link.close()
        proxy.stop()
        rig.runner.stop()


def test_duplicated_frames_are_dropped_and_counted_not_metered_twice():
    """20 % of the datagrams twice (the campaign's row): each copy of a frame (same sysid, compid,
    seq, msgid, checksum) is dropped and counted, so the achieved rates are the vehicle's (they read
    20 % high before), and no copy passes for a reboot."""
    h, stats, _ = _through_proxy(ProxySpec(duplicate=0.2, seed=3), 5.0)
    assert stats.duplicated > 50
    assert h.counters["duplicates"] > 20  # the copies from the vehicle (the rest went up)
    assert h.reboots_detected == 0 and h.counters["false_clock_jumps"] == 0
    att, req = h.rates_hz.get("ATTITUDE", 0.0), h.requested_hz["ATTITUDE"]
    assert 0.5 * req < att < 1.1 * req, (att, req)


def test_link_alive_on_every_valid_message_through_20_percent_loss():
    """20 % loss and 20 % duplication, both ways: the link's liveness is the newest valid message
    (about 100 a second), never the 1 Hz heartbeat, so it stays far below link_lost_s; the
    heartbeat's own age is reported next to it (it is what is older)."""
    ages: list[tuple[float, float]] = []
    h, stats, _ = _through_proxy(ProxySpec(loss=0.2, duplicate=0.2, seed=5), 6.0,
                                 lambda link: ages.append((link.health().message_age_s,
                                                           link.health().heartbeat_age_s)))
    assert stats.lost > 50 and stats.duplicated > 50
    assert len(ages) > 50
    worst = max(a for a, _ in ages)
    assert worst < 1.0, worst  # generous for a busy machine: the messages come every ~10 ms
    assert max(hb for _, hb in ages) >= worst
    assert h.connected and h.reboots_detected == 0
