"""Fixtures of the dashboard tests: one simulated flight for the whole package (real sockets)."""

from __future__ import annotations

import logging

import pytest

from groundstation.config import load_scenario
from tests.web.headless import SimFlight, open_sim_flight

SCENARIO = "paper-experiment"


@pytest.fixture(scope="package")
def flight() -> SimFlight:
    """The simulator with a connected, running flight application (no plan: the page flies)."""
    logging.getLogger("websockets").setLevel(logging.WARNING)
    # the vehicle disarms itself 10 s after arming on the ground (DISARM_DELAY): a page on a
    # saturated machine took longer than that from arming to the Take off click (load average
    # 13 on two cores), so the dashboard tests give it a minute
    cfg = load_scenario(SCENARIO, ["sim.autopilot.disarm_delay_s=60"])
    f = open_sim_flight(cfg)
    yield f
    f.stop()
