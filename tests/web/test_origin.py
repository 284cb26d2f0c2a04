"""Origin and Host rules of the dashboard (web/origin.py), without a server."""

from __future__ import annotations

import pytest
from websockets.datastructures import Headers

from web.origin import OriginPolicy, own_names, parse_origin

PORT = 8080


def _check(pol: OriginPolicy, host: str | None, origin: str | None, arrived_on: str = "127.0.0.1"):
    h = Headers()
    if host is not None:
        h["Host"] = host
    if origin is not None:
        h["Origin"] = origin
    return pol.check(h, arrived_on)


@pytest.fixture
def loopback() -> OriginPolicy:
    return OriginPolicy(own_names("127.0.0.1"), port=PORT)


@pytest.mark.parametrize(
    ("host", "origin"),
    [
        ("127.0.0.1:8080", "http://127.0.0.1:8080"),
        ("localhost:8080", "http://localhost:8080"),
        ("127.0.0.1:8080", "http://localhost:8080"),  # loopback names are equivalent
        ("[::1]:8080", "http://[::1]:8080"),
        ("LOCALHOST:8080", "https://localhost:8080"),
        ("127.0.0.1:8080", None),  # not a browser: the token still guards control
    ],
)
def test_own_origin_passes(loopback, host, origin) -> None:
    assert _check(loopback, host, origin) is None


@pytest.mark.parametrize(
    ("host", "origin", "why"),
    [
        ("127.0.0.1:8080", "http://evil.example", "Origin"),
        ("127.0.0.1:8080", "http://evil.example:8080", "Origin"),
        ("127.0.0.1:8080", "http://127.0.0.1:9999", "Origin"),  # another local server's page
        ("127.0.0.1:8080", "http://127.0.0.1", "Origin"),
        ("127.0.0.1:8080", "null", "Origin"),  # sandboxed frame, file://
        ("127.0.0.1:8080", "ws://127.0.0.1:8080", "Origin"),
        ("evil.example:8080", "http://evil.example:8080", "Host"),  # DNS rebinding
        ("evil.example:8080", None, "Host"),
        ("127.0.0.1:9999", None, "Host"),
        ("127.0.0.1", None, "Host"),  # port 80
        (None, None, "Host"),
        ("user@127.0.0.1:8080", None, "Host"),
    ],
)
def test_foreign_origin_or_host_is_refused(loopback, host, origin, why) -> None:
    reason = _check(loopback, host, origin)
    assert reason is not None and why in reason


def test_repeated_headers_are_refused(loopback) -> None:
    h = Headers([("Host", "127.0.0.1:8080"), ("Host", "evil.example:8080")])
    assert "Host" in (loopback.check(h, "127.0.0.1") or "")
    h = Headers([("Host", "127.0.0.1:8080"), ("Origin", "http://127.0.0.1:8080"), ("Origin", "http://x")])
    assert "several Origin" in (loopback.check(h, "127.0.0.1") or "")


def test_beyond_loopback_the_ip_it_arrived_on_and_extra_origins() -> None:
    pol = OriginPolicy(own_names("0.0.0.0"), port=PORT, extra_origins=("https://gs.example.org:443",))
    # typed the machine's LAN address: the IP literal the connection arrived on
    assert _check(pol, "192.168.1.20:8080", "http://192.168.1.20:8080", "192.168.1.20") is None
    assert _check(pol, "192.168.1.20:8080", None, "192.168.1.21") is not None
    assert _check(pol, "localhost:8080", "http://localhost:8080") is None
    # a reverse proxy named in web.allowed_origins
    assert _check(pol, "gs.example.org", "https://gs.example.org", "10.0.0.1") is None
    assert _check(pol, "gs.example.org", "https://evil.example", "10.0.0.1") is not None
    with pytest.raises(ValueError, match="allowed_origins"):
        OriginPolicy(frozenset(), extra_origins=("gs.example.org",))


def test_parse_origin() -> None:
    assert parse_origin("http://127.0.0.1:8080") == ("http", "127.0.0.1", 8080)
    assert parse_origin("https://[::1]") == ("https", "::1", 443)
    for bad in ("null", "", "file://", "http://x/path", "http://x:99999", "javascript:1"):
        assert parse_origin(bad) is None, bad
