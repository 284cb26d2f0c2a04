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
    cfg = load_scenario(SCENARIO)
    f = open_sim_flight(cfg)
    yield f
    f.stop()
