"""Replay of recorded flights (tests/data/README.md): the same estimates and commands, exactly."""

from pathlib import Path

import pytest

from groundstation.logs.replay import replay

DATA = Path(__file__).resolve().parents[1] / "data"


@pytest.mark.parametrize("name, min_commands", [("replay-paper-experiment", 50), ("replay-video-cut", 150)])
def test_recorded_fixture_replays_exactly(name, min_commands):
    res = replay(DATA / name)
    assert res.commands >= min_commands and res.estimates >= 300 and res.frames >= 300
    assert res.command_max_abs_diff == 0.0
    assert res.estimate_max_abs_diff == 0.0
    assert res.exact
    # the loop logs one estimate per iteration, predicted to the iteration's time
    assert res.estimates_other_instant == 0 and res.estimates_repeated == 0


def test_a_changed_gain_changes_the_commands():
    """The comparison can fail: with another kD the replayed commands differ from the log's."""
    res = replay(DATA / "replay-paper-experiment", ["control.kd=2.0"])
    assert res.commands > 0 and res.command_max_abs_diff > 1e-6 and not res.exact
