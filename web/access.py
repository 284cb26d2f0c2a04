"""Who may act from which browser tab: the token, per-tab unlock and the one controlling tab.

viser has no authentication of its own: any tab that reaches the port can press any button. The
dashboard therefore keeps, on the server, which tabs (viser client ids) have shown the operator
token and which single tab holds control. Every control callback asks
:meth:`AccessControl.may_control` (or :meth:`may_abort`) before it builds a request; the page's
buttons are only a view.

Rules:
- No token configured (loopback only): every tab is unlocked.
- A token configured: a tab is watch-only until it submits the token (compared in constant time;
  a few wrong tries lock that tab out for a while).
- One unlocked tab holds control at a time. The first unlocked tab takes it when nobody holds it;
  another unlocked tab takes it over explicitly (the hand-over is announced to every tab); a tab
  that closes releases it.
- Abort → LAND is allowed from any unlocked tab, controlling or not (safety first), never from a
  watch-only tab.
"""

from __future__ import annotations

import hmac
import ipaddress
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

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
            "reaches the port could arm the vehicle. Give --web-token TOKEN (or web.token), or "
            "bind 127.0.0.1"
        )


@dataclass(frozen=True)
class Handover:
    """A change of the controlling tab (None = nobody)."""

    t_s: float
    old: int | None
    new: int | None
    reason: str


class AccessControl:
    """Per-tab access state; thread-safe (viser runs callbacks on a thread pool)."""

    def __init__(
        self,
        token: str = "",
        *,
        attempts: int = 5,
        lockout_s: float = 10.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self._token = token.encode()
        self._attempts = attempts
        self._lockout_s = lockout_s
        self._clock = clock
        self._lock = threading.Lock()
        self._unlocked: set[int] = set()
        self._connected: set[int] = set()
        self._failures: dict[int, int] = {}
        self._locked_until: dict[int, float] = {}
        self._controller: int | None = None
        self._since_s = clock()
        self.handovers: list[Handover] = []

    @property
    def token_required(self) -> bool:
        return bool(self._token)

    @property
    def controller(self) -> int | None:
        return self._controller

    @property
    def controller_since_s(self) -> float:
        return self._since_s

    def unlocked(self, cid: int) -> bool:
        with self._lock:
            return cid in self._unlocked

    # --- tab lifecycle ------------------------------------------------------------------------

    def connect(self, cid: int) -> Handover | None:
        with self._lock:
            self._connected.add(cid)
            if self._token:
                return None
            self._unlocked.add(cid)
            return self._claim_if_free(cid, "first tab")

    def disconnect(self, cid: int) -> Handover | None:
        with self._lock:
            self._connected.discard(cid)
            self._unlocked.discard(cid)
            self._failures.pop(cid, None)
            self._locked_until.pop(cid, None)
            if self._controller == cid:
                return self._set(None, f"tab #{cid} closed")
            return None

    def unlock(self, cid: int, token: str) -> tuple[bool, str, Handover | None]:
        """Check the token a tab submitted; returns (ok, message, hand-over if it took control)."""
        with self._lock:
            if not self._token:
                return True, "no token is configured: this tab is unlocked", None
            if cid in self._unlocked:
                return True, "already unlocked", None
            now = self._clock()
            until = self._locked_until.get(cid, 0.0)
            if now < until:
                return False, f"too many wrong tokens: wait {until - now:.0f} s", None
            if hmac.compare_digest(token.strip().encode(), self._token):
                self._unlocked.add(cid)
                self._failures.pop(cid, None)
                return True, "unlocked", self._claim_if_free(cid, "unlocked")
            n = self._failures.get(cid, 0) + 1
            self._failures[cid] = n
            if n >= self._attempts:
                self._failures[cid] = 0
                self._locked_until[cid] = now + self._lockout_s
                return False, f"wrong token; locked for {self._lockout_s:g} s", None
            return False, f"wrong token ({self._attempts - n} tries left)", None

    # --- control ------------------------------------------------------------------------------

    def take_control(self, cid: int) -> tuple[bool, str, Handover | None]:
        with self._lock:
            if cid not in self._unlocked:
                return False, self._watch_reason(), None
            if self._controller == cid:
                return True, "this tab already has control", None
            old = self._controller
            reason = "taken over" if old is not None else "taken"
            return True, "this tab has control", self._set(cid, f"tab #{cid} {reason} control")

    def release(self, cid: int) -> Handover | None:
        with self._lock:
            if self._controller != cid:
                return None
            return self._set(None, f"tab #{cid} released control")

    def may_control(self, cid: int) -> str | None:
        """Why tab ``cid`` may not send a control request now, or None when it may."""
        with self._lock:
            if cid not in self._unlocked:
                return self._watch_reason()
            if self._controller != cid:
                who = "no tab" if self._controller is None else f"tab #{self._controller}"
                return f"this tab does not have control ({who} has): press 'Take control' first"
            return None

    def may_abort(self, cid: int) -> str | None:
        """Abort needs an unlocked tab, not control."""
        with self._lock:
            return None if cid in self._unlocked else self._watch_reason()

    # --- internals ----------------------------------------------------------------------------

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
