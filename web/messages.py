"""The message log (issue 14 §4): the vehicle's STATUSTEXTs and the ground station's own events
(state transitions with their reasons, failsafes, every accepted or refused request, hand-overs)
in one scrollable list, newest first, coloured by severity, with an unread count per tab.

:class:`MessageLog` (shared by every tab) owns the entries and what of the snapshot it has already
taken in; :meth:`MessageLog.ingest` returns the failsafes that are new since the previous snapshot
(the dashboard's toasts). :class:`TabMessages` is one tab's unread count and "Mark read" button.
Times are shown relative to the arming, or to the flight's start (:func:`web.panels.rel_time`).
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from html import escape
from typing import Any, TypeVar

from groundstation.flight.fsm import FlightState
from groundstation.flight.snapshot import AppSnapshot
from groundstation.flight.types import FailsafeEvent
from web.panels import AMBER, BLUE, GREY, RED, badge, rel_time

# MAV_SEVERITY, used for the ground station's own events too
ERROR, WARNING, NOTICE, INFO = 3, 4, 5, 6
_COLOUR = {0: RED, 1: RED, 2: RED, 3: RED, 4: AMBER, 5: BLUE, 6: "inherit", 7: GREY}
_WORD = {0: "EMERG", 1: "ALERT", 2: "CRIT", 3: "ERROR", 4: "WARN", 5: "NOTICE", 6: "INFO", 7: "DEBUG"}
_BAD_STATES = (FlightState.ABORTED, FlightState.LANDING, FlightState.DISCONNECTED)

T = TypeVar("T")


@dataclass(frozen=True)
class Entry:
    when: str
    """the time as shown ("T+12.3 s", "start+4.0 s", or the wall clock for a tab's event)"""
    severity: int
    """MAV_SEVERITY: 0 emergency .. 7 debug"""
    source: str
    """"vehicle", "station" or "tab #N\""""
    text: str


def _after(items: Sequence[T], last: T | None) -> Sequence[T]:
    """The items after ``last`` (compared by identity: the snapshot hands on the application's own
    records); all of them when ``last`` is None or no longer among them."""
    if last is None:
        return items
    for i in range(len(items) - 1, -1, -1):
        if items[i] is last:
            return items[i + 1:]
    return items


class MessageLog:
    """The entries, newest last; thread-safe (tab callbacks add to it from viser's pool)."""

    def __init__(self, capacity: int = 300) -> None:
        self._lock = threading.Lock()
        self._entries: deque[Entry] = deque(maxlen=capacity)
        self.total = 0
        """entries ever added (a tab's unread count is against it)"""
        self._last_tr: Any = None
        self._last_fs: Any = None
        self._last_text: Any = None
        self._first = True
        self._html: tuple[int, str] = (-1, "")

    def add(self, e: Entry) -> None:
        with self._lock:
            self._entries.append(e)
            self.total += 1

    def entries(self) -> list[Entry]:
        with self._lock:
            return list(self._entries)

    def ingest(self, s: AppSnapshot) -> list[FailsafeEvent]:
        """Take in what is new in ``s``: transitions, failsafes, vehicle messages. Returns the
        failsafes new since the previous snapshot (none for the first: those are only listed)."""
        trs = _after(s.transitions, self._last_tr)
        texts = _after(s.vehicle_messages, self._last_text)
        fss = _after(s.failsafes, self._last_fs)
        new: list[tuple[float, Entry]] = []
        for tr in trs:
            sev = WARNING if tr.new in _BAD_STATES and "operator" not in tr.reason else INFO
            new.append((tr.t_s, Entry(rel_time(tr.t_s, s), sev, "station",
                                      f"{tr.old.value} → {tr.new.value}: {tr.reason}")))
        for f in fss:
            new.append((f.t_s, Entry(rel_time(f.t_s, s), WARNING if f.alarm else 2, "station",
                                     f"failsafe {f.kind.value}: {f.reason} → {f.action}")))
        for m in texts:
            new.append((m.t_recv_s, Entry(rel_time(m.t_recv_s, s), int(m.severity), "vehicle",
                                          m.text)))
        for _, e in sorted(new, key=lambda x: x[0]):
            self.add(e)
        if trs:
            self._last_tr = trs[-1]
        if texts:
            self._last_text = texts[-1]
        if fss:
            self._last_fs = fss[-1]
        first, self._first = self._first, False
        return [] if first else list(fss)

    def html(self, limit: int = 150) -> str:
        """The newest ``limit`` entries, newest first, in a scrolling box (rebuilt only when an
        entry was added)."""
        total = self.total
        if self._html[0] == total:
            return self._html[1]
        rows = []
        for e in reversed(self.entries()[-limit:]):
            c = _COLOUR.get(e.severity, "inherit")
            rows.append(
                f"<div data-testid='log-entry' data-severity='{e.severity}' style='color:{c};"
                f"border-bottom:1px solid #eee;padding:1px 0'><small style='color:{GREY}'>"
                f"{escape(e.when)} · {escape(e.source)} · {_WORD.get(e.severity, '?')}</small> "
                f"{escape(e.text)}</div>")
        body = "".join(rows) or f"<div style='color:{GREY}'>no messages yet</div>"
        html = (f"<div data-testid='message-log' style='max-height:220px;overflow-y:auto;"
                f"font-size:0.8em'>{body}</div>")
        self._html = (total, html)
        return html


class TabMessages:
    """One tab's unread count (entries since its last "Mark read") and the button."""

    def __init__(self, gui: Any, log: MessageLog, order: float) -> None:
        self.log = log
        self._seen = 0
        self._shown = -1
        self.unread = gui.add_html("", order=order)
        self.mark = gui.add_button("Mark read", order=order + 0.1, hint="clear the unread count")
        self.mark.on_click(lambda _e: self.mark_read())
        self.refresh()

    def mark_read(self) -> None:
        self._seen = self.log.total
        self.refresh()

    def refresh(self) -> None:
        n = self.log.total - self._seen
        if n == self._shown:
            return
        self._shown = n
        colour = RED if n else GREY
        self.unread.content = f"<div>{badge(f'{n} unread', colour, 'unread')}</div>"
