"""Every datagram twice, both ways (the fault proxy of the campaign, issue 12 §8): the pre-flight
parameter set-up still ends with the values it set. A duplicated answer to the read before a
PARAM_SET, with the old value, was taken as the vehicle's answer to the set: GUID_OPTIONS = 0, so
the pre-flight checks failed (and a stale ATC_ANGLE_BOOST would have mapped thrust wrongly)."""

from __future__ import annotations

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
