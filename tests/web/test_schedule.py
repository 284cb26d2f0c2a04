"""The dashboard's refresh schedule (issue 14 §5): each view at its rate on the poll grid, and at
most at its rate when the polls are late or stall (no catching up)."""

from __future__ import annotations

import numpy as np
import pytest

from web.schedule import Schedule


def _fires(polls: np.ndarray, every: float = 0.1, period: float = 0.05) -> list[float]:
    s = Schedule({"plot": every}, period)
    return [float(t) for t in polls if s.due("plot", float(t))]


def test_on_the_poll_grid_the_rate_is_kept():
    polls = np.arange(0.0, 10.0, 0.05) + 0.001  # polls a hair late, as wait() returns
    got = _fires(polls)
    assert len(got) == 100 and np.allclose(np.diff(got), 0.1)


def test_late_polls_and_stalls_never_exceed_the_rate():
    rng = np.random.default_rng(3)
    # a starved thread: polls 50-120 ms apart, and a 1 s stall now and then
    gaps = rng.uniform(0.05, 0.12, 400)
    gaps[::50] += 1.0
    polls = np.cumsum(gaps)
    got = _fires(polls)
    span = polls[-1] - polls[0]
    assert len(got) <= span / 0.1 + 1
    assert np.min(np.diff(got)) >= 0.1 - 0.025 - 1e-9  # never two refreshes a poll apart
    # after each stall one refresh, then the rate again: the next one an interval later
    for i in range(0, 400, 50)[1:]:
        after = [t for t in got if t >= polls[i]]
        if len(after) >= 2:
            assert after[1] - after[0] >= 0.075


def test_intervals_must_be_positive():
    with pytest.raises(ValueError):
        Schedule({"plot": 0.0}, 0.05)
    with pytest.raises(ValueError):
        Schedule({"plot": 0.1}, 0.0)
