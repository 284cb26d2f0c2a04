"""The live plots' decimation (issue 14 §5): at most so many rows per refresh, the same samples
from one refresh to the next as the window slides, and always the newest."""

from __future__ import annotations

import numpy as np
import pytest

from web.plots import N_COLS, T, decimate


def _rows(first: int, n: int) -> np.ndarray:
    """``n`` rows whose time column is their absolute index in the history, from ``first``."""
    rows = np.zeros((n, N_COLS))
    rows[:, T] = np.arange(first, first + n)
    return rows


def test_decimation_keeps_at_most_max_points_the_same_ones_and_the_newest():
    a = decimate(_rows(200, 800), count=1000, max_points=400)
    b = decimate(_rows(201, 800), count=1001, max_points=400)  # one sample later
    assert len(a) <= 400 and len(b) <= 400 and len(a) > 200
    assert a[-1, T] == 999 and b[-1, T] == 1000  # the newest always in
    ta, tb = set(a[:-1, T]), set(b[:-1, T])
    k = int(a[1, T] - a[0, T])
    assert k == 3 and all(t % k == 0 for t in ta | tb)
    assert len(ta & tb) >= len(ta) - 1  # the window slid: the same samples, none shifted


def test_short_windows_are_sent_whole_and_a_bad_limit_is_refused():
    rows = _rows(0, 50)
    assert decimate(rows, count=50, max_points=400) is rows
    with pytest.raises(ValueError):
        decimate(rows, count=50, max_points=1)
