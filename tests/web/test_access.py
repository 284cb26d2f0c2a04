"""Access rules of the dashboard (web/access.py): the token and where it comes from, one
controller, lock-out with back-off and rate limits per client address, the bind check."""

from __future__ import annotations

import pytest

from groundstation.config import ConfigError
from web.access import TOKEN_ENV, AccessControl, check_bind, is_loopback, resolve_token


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


def test_first_unlocked_tab_controls_others_take_over() -> None:
    a = AccessControl("s3cret")
    assert a.connect(1, "127.0.0.1") is None and a.controller is None  # watch-only
    ok, _, h = a.unlock(1, "s3cret")
    assert ok and h is not None and h.new == 1 and a.controller == 1
    h = a.connect(2, "127.0.0.1", authenticated=True)  # the session cookie of /?token=...
    assert h is None and a.unlocked(2)  # unlocked, watching the controller
    assert a.may_control(1) is None
    assert "does not have control" in (a.may_control(2) or "")
    assert a.may_abort(2) is None  # any unlocked tab may abort
    ok, _, h = a.take_control(2)
    assert ok and h is not None and (h.old, h.new) == (1, 2)
    assert a.may_control(1) is not None and a.may_control(2) is None
    h = a.disconnect(2)
    assert h is not None and h.new is None and a.controller is None
    assert "no tab" in (a.may_control(1) or "")


def test_there_is_always_a_token() -> None:
    with pytest.raises(ValueError):
        AccessControl("")
    with pytest.raises(ValueError):
        AccessControl("   ")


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


def test_lockout_is_per_address_survives_reconnect_and_backs_off() -> None:
    clock = FakeTime()
    a = AccessControl("s3cret", attempts=3, lockout_s=10.0, lockout_max_s=35.0, clock=clock)
    cid = 0

    def fresh_tab(addr: str = "10.0.0.5") -> int:
        """A reload: the old tab goes, a new one (a new client id) comes from the same address."""
        nonlocal cid
        a.disconnect(cid)
        cid += 1
        a.connect(cid, addr)
        return cid

    waits = []
    for _ in range(4):
        for _ in range(3):  # each wrong try from a new tab: the count is the address's
            ok, msg, _ = a.unlock(fresh_tab(), "guess")
            assert not ok
        assert "locked out" in msg
        ok, msg, _ = a.unlock(fresh_tab(), "s3cret")  # even the right token waits
        assert not ok and "wait" in msg
        wait = float(msg.split("wait ")[1].split(" s")[0])
        waits.append(wait)
        clock.t += wait - 0.5
        assert not a.unlock(fresh_tab(), "s3cret")[0]  # still locked just before the end
        clock.t += 1.0
    assert waits == [10.0, 20.0, 35.0, 35.0]  # doubling, capped at lockout_max_s
    # another address is not affected
    assert a.unlock(fresh_tab("10.0.0.6"), "s3cret")[0]
    # the right token after the wait clears the record: the next lock-out is the first again
    assert a.unlock(fresh_tab(), "s3cret")[0]
    for _ in range(3):
        ok, msg, _ = a.unlock(fresh_tab(), "guess")
    assert "locked out for 10 s" in msg
    # the token from the URL (check_token) counts for the same address
    assert "wait" in a.check_token("10.0.0.5", "s3cret")[1]


def test_control_requests_are_rate_limited_per_address() -> None:
    clock = FakeTime()
    a = AccessControl("s3cret", rate_hz=2.0, burst=4, clock=clock)
    a.connect(1, "10.0.0.5", authenticated=True)  # in control
    a.connect(2, "10.0.0.5", authenticated=True)  # same address, not in control
    a.connect(3, "10.0.0.9", authenticated=True)
    assert a.controller == 1
    assert all(a.may_control(1) is None for _ in range(4))  # the burst
    why = a.may_control(1)
    assert why is not None and "too many control requests from 10.0.0.5" in why
    assert a.may_abort(1) is None  # Abort is never limited
    assert "too many" in (a.take_control(2)[1])  # the bucket is the address's, not the tab's
    assert a.take_control(3)[0]  # another address has its own
    assert a.take_control(1)[1].startswith("too many")
    clock.t += 0.5  # 2/s: one more request
    ok, _, _ = a.take_control(1)
    assert ok and a.may_control(1) is not None
    clock.t += 0.5
    assert a.may_control(1) is None


def test_token_sources(tmp_path, monkeypatch) -> None:
    monkeypatch.delenv(TOKEN_ENV, raising=False)
    t = resolve_token(None, "", "", {})
    assert t.generated and len(t.value) >= 24
    assert resolve_token(None, "", "", {}).value != t.value  # random per run
    assert resolve_token(None, "cfg", "", {}).value == "cfg"
    f = tmp_path / "token"
    f.write_text("from-file\n")
    assert resolve_token(None, "cfg", str(f), {}).value == "from-file"
    env = {TOKEN_ENV: "from-env"}
    t = resolve_token(None, "cfg", str(f), env)
    assert t.value == "from-env" and TOKEN_ENV in t.source and "from-env" not in t.source
    assert resolve_token("arg", "cfg", str(f), env).value == "arg"
    with pytest.raises(ConfigError, match="web.token_file"):
        resolve_token(None, "", str(tmp_path / "missing"), {})
    (tmp_path / "empty").write_text("\n")
    with pytest.raises(ConfigError, match="empty"):
        resolve_token(None, "", str(tmp_path / "empty"), {})


def test_wrong_tokens_lock_the_tab_out() -> None:
    clock = FakeTime()
    a = AccessControl("s3cret", attempts=3, lockout_s=10.0, clock=clock)
    a.connect(1, "10.0.0.5")
    for _ in range(3):
        ok, msg, _ = a.unlock(1, "guess")
        assert not ok
    assert "locked" in msg
    ok, msg, _ = a.unlock(1, "s3cret")  # even the right token waits
    assert not ok and "wait" in msg
    clock.t += 10.5
    ok, _, _ = a.unlock(1, "s3cret")
    assert ok
