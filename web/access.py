"""Who may act from which browser tab: the token, unlock, the one controlling tab, per-address
lock-out and rate limits.

viser has no authentication of its own: any tab that reaches the port can press any button (and
:mod:`web.origin` keeps other web pages from reaching it at all). The dashboard therefore keeps, on
the server, which tabs (viser client ids) have shown the operator token and which single tab holds
control. Every control callback asks :meth:`AccessControl.may_control` (or :meth:`may_abort`)
before it builds a request; the page's buttons are only a view.

Rules:
- There is always a token: the configured one, else one made at random for this run
  (:func:`resolve_token`), printed with the URL by the CLI. A tab is watch-only until it submits
  the token (compared in constant time), or until it connects with the session cookie that
  ``/?token=...`` sets (:mod:`web.origin`).
- Wrong tokens count per client address (not per tab: a reload or a new tab does not reset them).
  ``attempts`` wrong tokens lock the address out for ``lockout_s``; each further lock-out doubles,
  up to ``lockout_max_s``; the right token (after the wait) clears the record.
- Control requests (take control, every control but Abort) are rate-limited per client address by
  a token bucket (``rate_hz``, ``burst``). Abort is never rate-limited.
- One unlocked tab holds control at a time. The first unlocked tab takes it when nobody holds it;
  another unlocked tab takes it over explicitly (the hand-over is announced to every tab); a tab
  that closes releases it.
- Abort → LAND is allowed from any unlocked tab, controlling or not (safety first), never from a
  watch-only tab.

Note: on loopback every local client has the address 127.0.0.1, so a local program guessing
tokens also makes the operator's tabs wait; browsers' pages from other sites never get that far.
"""

from __future__ import annotations

import hmac
import ipaddress
import secrets
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

from groundstation.config.spec import ConfigError


def is_loopback(host: str) -> bool:
    """True for 127.0.0.0/8, ::1 and ``localhost``; any other name or address is beyond loopback."""
    h = host.strip().strip("[]")
    if h.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(h).is_loopback
    except ValueError:
        return False


TOKEN_ENV = "GS_WEB_TOKEN"


@dataclass(frozen=True)
class Token:
    value: str
    source: str
    """where it came from, for the terminal: never the token itself"""

    @property
    def generated(self) -> bool:
        return self.source == "generated"


def resolve_token(
    explicit: str | None, config_token: str, token_file: str, environ: Mapping[str, str]
) -> Token:
    """The operator token: ``explicit`` (an argument), else the environment variable
    ``GS_WEB_TOKEN``, else the file ``web.token_file`` (first line), else ``web.token``, else a random
    one for this run (``secrets.token_urlsafe(24)``). A token file that cannot be read or is empty is
    a ConfigError naming the key and the file."""
    if explicit:
        return Token(explicit.strip(), "argument")
    env = environ.get(TOKEN_ENV, "").strip()
    if env:
        return Token(env, f"environment variable {TOKEN_ENV}")
    if token_file:
        path = Path(token_file).expanduser()
        try:
            lines = path.read_text(encoding="utf-8").splitlines()
        except (OSError, UnicodeDecodeError) as exc:
            raise ConfigError(f"web.token_file = {token_file!r}: cannot read it ({exc})") from exc
        value = lines[0].strip() if lines else ""
        if not value:
            raise ConfigError(f"web.token_file = {token_file!r}: the file is empty")
        return Token(value, f"file {token_file}")
    if config_token.strip():
        return Token(config_token.strip(), "config web.token")
    return Token(secrets.token_urlsafe(24), "generated")


def check_bind(host: str, token: str) -> None:
    """Refuse to listen beyond loopback without an operator token.

    Raises :class:`~groundstation.config.ConfigError` (a ValueError) so the CLI reports it as a
    configuration error (exit code 2).
    """
    if not host.strip():
        raise ConfigError("web.host: the dashboard address is empty")
    if not is_loopback(host) and not token:
        raise ConfigError(
            f"web.host = {host!r} is beyond loopback but no operator token is set: anyone who "
            "reaches the port could arm the vehicle. Set one in the environment variable "
            f"{TOKEN_ENV} or a file named by web.token_file (or web.token), or bind 127.0.0.1"
        )


@dataclass(frozen=True)
class Handover:
    """A change of the controlling tab (None = nobody)."""

    t_s: float
    old: int | None
    new: int | None
    reason: str


@dataclass
class _Address:
    """What the access rules remember of one client address (kept across reconnects)."""

    failures: int = 0
    lockouts: int = 0
    locked_until_s: float = 0.0
    bucket: float = 0.0
    bucket_t_s: float | None = None


class AccessControl:
    """Per-tab and per-address access state; thread-safe (viser runs callbacks on a thread pool,
    the URL login runs on viser's event loop)."""

    def __init__(
        self,
        token: str,
        *,
        attempts: int = 5,
        lockout_s: float = 10.0,
        lockout_max_s: float = 600.0,
        rate_hz: float = 5.0,
        burst: int = 10,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if not token.strip():
            raise ValueError("AccessControl needs a token (see resolve_token)")
        self._token = token.strip().encode()
        self._attempts = attempts
        self._lockout_s = lockout_s
        self._lockout_max_s = max(lockout_max_s, lockout_s)
        self._rate_hz = rate_hz
        self._burst = float(max(burst, 1))
        self._clock = clock
        self._lock = threading.Lock()
        self._unlocked: set[int] = set()
        self._addr_of: dict[int, str] = {}
        self._addresses: dict[str, _Address] = {}
        self._controller: int | None = None
        self._since_s = clock()
        self.handovers: list[Handover] = []

    @property
    def token_required(self) -> bool:
        return True

    @property
    def controller(self) -> int | None:
        return self._controller

    @property
    def controller_since_s(self) -> float:
        return self._since_s

    def unlocked(self, cid: int) -> bool:
        with self._lock:
            return cid in self._unlocked

    def address(self, cid: int) -> str:
        with self._lock:
            return self._addr_of.get(cid, "?")

    # --- tab lifecycle ------------------------------------------------------------------------

    def connect(self, cid: int, addr: str = "?", *, authenticated: bool = False) -> Handover | None:
        """A tab connected from ``addr``; ``authenticated`` when it carried the session cookie."""
        with self._lock:
            self._addr_of[cid] = addr
            if not authenticated:
                return None
            self._unlocked.add(cid)
            return self._claim_if_free(cid, "signed in")

    def disconnect(self, cid: int) -> Handover | None:
        with self._lock:
            self._addr_of.pop(cid, None)
            self._unlocked.discard(cid)
            if self._controller == cid:
                return self._set(None, f"tab #{cid} closed")
            return None

    def check_token(self, addr: str, token: str) -> tuple[bool, str]:
        """The token from ``addr`` (a tab's field, or the URL): lock-out and back-off per address."""
        with self._lock:
            return self._check_token(addr, token)

    def unlock(self, cid: int, token: str) -> tuple[bool, str, Handover | None]:
        """Check the token a tab submitted; returns (ok, message, hand-over if it took control)."""
        with self._lock:
            if cid in self._unlocked:
                return True, "already unlocked", None
            ok, msg = self._check_token(self._addr_of.get(cid, "?"), token)
            if not ok:
                return False, msg, None
            self._unlocked.add(cid)
            return True, "unlocked", self._claim_if_free(cid, "unlocked")

    # --- control ------------------------------------------------------------------------------

    def take_control(self, cid: int) -> tuple[bool, str, Handover | None]:
        with self._lock:
            if cid not in self._unlocked:
                return False, self._watch_reason(), None
            if self._controller == cid:
                return True, "this tab already has control", None
            slow = self._rate_limited(cid)
            if slow:
                return False, slow, None
            old = self._controller
            reason = "taken over" if old is not None else "taken"
            return True, "this tab has control", self._set(cid, f"tab #{cid} {reason} control")

    def release(self, cid: int) -> Handover | None:
        with self._lock:
            if self._controller != cid:
                return None
            return self._set(None, f"tab #{cid} released control")

    def may_control(self, cid: int) -> str | None:
        """Why tab ``cid`` may not send a control request now, or None when it may (a request that
        may go counts against its address's rate limit)."""
        with self._lock:
            if cid not in self._unlocked:
                return self._watch_reason()
            if self._controller != cid:
                who = "no tab" if self._controller is None else f"tab #{self._controller}"
                return f"this tab does not have control ({who} has): press 'Take control' first"
            return self._rate_limited(cid)

    def may_abort(self, cid: int) -> str | None:
        """Abort needs an unlocked tab, not control, and is never rate-limited."""
        with self._lock:
            return None if cid in self._unlocked else self._watch_reason()

    # --- internals ----------------------------------------------------------------------------

    def _check_token(self, addr: str, token: str) -> tuple[bool, str]:
        a = self._addresses.setdefault(addr, _Address())
        now = self._clock()
        if now < a.locked_until_s:
            return False, f"too many wrong tokens from {addr}: wait {a.locked_until_s - now:.0f} s"
        if hmac.compare_digest(token.strip().encode(), self._token):
            a.failures = a.lockouts = 0
            return True, "unlocked"
        a.failures += 1
        if a.failures >= self._attempts:
            wait = min(self._lockout_s * 2.0**a.lockouts, self._lockout_max_s)
            a.failures = 0
            a.lockouts += 1
            a.locked_until_s = now + wait
            return False, f"wrong token; {addr} locked out for {wait:g} s"
        return False, f"wrong token ({self._attempts - a.failures} tries left)"

    def _rate_limited(self, cid: int) -> str | None:
        """Take one request from the address's bucket; a reason when it is empty."""
        addr = self._addr_of.get(cid, "?")
        a = self._addresses.setdefault(addr, _Address())
        now = self._clock()
        if a.bucket_t_s is None:
            a.bucket = self._burst
        else:
            a.bucket = min(self._burst, a.bucket + (now - a.bucket_t_s) * self._rate_hz)
        a.bucket_t_s = now
        if a.bucket < 1.0:
            return (
                f"too many control requests from {addr} "
                f"(at most {self._rate_hz:g}/s, bursts of {self._burst:g}): slow down"
            )
        a.bucket -= 1.0
        return None

    def _watch_reason(self) -> str:
        return "refused: this tab is watch-only; enter the operator token to unlock it"

    def _claim_if_free(self, cid: int, why: str) -> Handover | None:
        if self._controller is None:
            return self._set(cid, f"tab #{cid} took control ({why})")
        return None

    def _set(self, new: int | None, reason: str) -> Handover:
        h = Handover(self._clock(), self._controller, new, reason)
        self._controller = new
        self._since_s = h.t_s
        self.handovers.append(h)
        del self.handovers[:-100]
        return h
