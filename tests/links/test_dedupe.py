"""Exact MAVLink duplicates (drivers.mavlink.dedupe): pure logic."""

import pytest

from drivers.mavlink.dedupe import DuplicateFilter


def test_a_copy_within_the_window_is_a_duplicate_and_counted():
    f = DuplicateFilter(window_s=0.5)
    key = (1, 1, 17, 30, 0xBEEF)
    assert not f.is_duplicate(key, 10.0)
    assert f.is_duplicate(key, 10.001)
    assert f.is_duplicate(key, 10.4)
    assert f.duplicates == 2
    # another seq, checksum, sender or message: a new frame
    for other in ((1, 1, 18, 30, 0xBEEF), (1, 1, 17, 30, 0xBEEE), (2, 1, 17, 30, 0xBEEF),
                  (1, 1, 17, 31, 0xBEEF)):
        assert not f.is_duplicate(other, 10.41)
    assert f.duplicates == 2


def test_the_same_key_after_the_window_is_a_new_frame():
    """seq wraps after 256 frames: the same number, message and checksum seconds later is new."""
    f = DuplicateFilter(window_s=0.5)
    key = (1, 1, 0, 0, 0x1234)
    assert not f.is_duplicate(key, 1.0)
    assert not f.is_duplicate(key, 1.6)
    assert f.is_duplicate(key, 1.7)
    assert f.duplicates == 1


def test_memory_is_bounded():
    f = DuplicateFilter(window_s=1.0, capacity=100)
    for k in range(10_000):
        f.is_duplicate((1, 1, k % 256, k, 0), 5.0)  # all within the window
    assert len(f._order) <= 101 and len(f._seen) <= 101


def test_window_must_be_positive():
    with pytest.raises(ValueError, match="window_s"):
        DuplicateFilter(window_s=0.0)
