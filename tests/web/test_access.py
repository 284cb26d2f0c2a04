"""Access rules of the dashboard (web/access.py): token per tab, one controller, bind check."""

from __future__ import annotations

import pytest

from groundstation.config import ConfigError
from web.access import AccessControl, check_bind, is_loopback


class FakeTime:
    """A settable clock for the lock-out (the rule under test is time-based)."""

    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


@pytest.mark.parametrize("host", ["127.0.0.1", "127.0.0.53", "::1", "[::1]", "localhost"])
def test_loopback_hosts(host: str) -> None:
    assert is_loopback(host)
    check_bind(host, "")  # allowed without a token


@pytest.mark.parametrize("host", ["0.0.0.0", "::", "192.168.1.20", "groundstation.local"])
def test_beyond_loopback_needs_a_token(host: str) -> None:
    assert not is_loopback(host)
    with pytest.raises(ValueError, match="token") as exc:
        check_bind(host, "")
    assert isinstance(exc.value, ConfigError)  # the CLI reports it as a configuration error
    check_bind(host, "s3cret")


def test_no_token_first_tab_controls_others_take_over() -> None:
    a = AccessControl("")
    h = a.connect(1)
    assert h is not None and h.new == 1 and a.controller == 1
    assert a.connect(2) is None  # unlocked, watching the controller
    assert a.may_control(1) is None
    assert "does not have control" in (a.may_control(2) or "")
    assert a.may_abort(2) is None  # any unlocked tab may abort
    ok, _, h = a.take_control(2)
    assert ok and h is not None and (h.old, h.new) == (1, 2)
    assert a.may_control(1) is not None and a.may_control(2) is None
    h = a.disconnect(2)
    assert h is not None and h.new is None and a.controller is None
    assert "no tab" in (a.may_control(1) or "")


def test_token_required_watch_only_until_unlocked() -> None:
    a = AccessControl("s3cret")
    assert a.connect(7) is None and a.controller is None
    for check in (a.may_control, a.may_abort):
        assert "watch-only" in (check(7) or "")
    ok, _, _ = a.take_control(7)
    assert not ok
    ok, msg, _ = a.unlock(7, "wrong")
    assert not ok and "wrong token" in msg
    ok, _, h = a.unlock(7, "s3cret")
    assert ok and h is not None and h.new == 7
    assert a.may_control(7) is None


def test_wrong_tokens_lock_the_tab_out() -> None:
    clock = FakeTime()
    a = AccessControl("s3cret", attempts=3, lockout_s=10.0, clock=clock)
    a.connect(1)
    for _ in range(3):
        ok, msg, _ = a.unlock(1, "guess")
        assert not ok
    assert "locked" in msg
    ok, msg, _ = a.unlock(1, "s3cret")  # even the right token waits
    assert not ok and "wait" in msg
    clock.t += 10.5
    ok, _, _ = a.unlock(1, "s3cret")
    assert ok
