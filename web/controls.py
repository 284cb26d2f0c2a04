"""Per-tab controls: access (token, take/release control), Abort, arming with confirmation,
take-off, engagement, set-points and gains with the live region (23) check.

Every element here is created with ``client.gui`` (one browser tab), so what one tab types never
shows up in another tab's inputs. Each click is checked on the server (:class:`AccessControl`) and
then becomes a :class:`Request` to the flight application with ``source="web:<client id>"``; the
:class:`RequestResult` reason is shown in the tab (result line and a notification). Nothing here
calls a driver.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from html import escape
from typing import Any

import viser

from groundstation.flight.requests import Request, RequestKind, RequestResult
from groundstation.flight.snapshot import AppSnapshot
from web import edits
from web.access import AccessControl, Handover
from web.alert import FailsafeSound
from web.buttons import Access, buttons_view, reasons_html
from web.messages import INFO, WARNING, Entry, MessageLog, TabMessages
from web.panels import AMBER, GREEN, GREY, RED, badge, rel_time
from web.readiness import ButtonView

log = logging.getLogger(__name__)

FLIGHT = ("abort", "take", "arm", "disarm", "takeoff", "excite", "engage", "disengage")
TUNING = ("apply_sp", "apply_gains")


@dataclass(frozen=True)
class Containers:
    """Server-scoped folders the per-tab elements are placed in (created once by the dashboard)."""

    safety: Any
    """the small floating panel that never scrolls away: Abort lives there"""
    access: Any
    flight: Any
    tuning: Any
    messages: Any
    """the message log's folder: the tab's unread count goes there"""


def _num(handle: Any) -> float:
    """The number in an input; NaN when the field is empty or not a number (then refused)."""
    try:
        return float(handle.value)
    except (TypeError, ValueError):
        return float("nan")


class TabControls:
    """The controls of one browser tab."""

    def __init__(
        self,
        client: viser.ClientHandle,
        app: Any,
        access: AccessControl,
        where: Containers,
        on_handover: Callable[[Handover], None],
        log: MessageLog,
    ) -> None:
        self.client = client
        self.cid = client.client_id
        self.app = app
        self.access = access
        self.on_handover = on_handover
        self.log = log
        self.cfg = app.cfg
        self._lock = threading.Lock()
        self.results: list[tuple[str, RequestResult]] = []
        gui = client.gui
        snap = app.snapshot()
        c = self.cfg.control
        kp0, kd0 = (snap.kp, snap.kd) if snap is not None else (c.kp, c.kd)
        w0, v0 = (
            (snap.omega_star, snap.v_star_mps) if snap is not None else (c.omega_star, c.v_star_mps)
        )

        with where.safety:
            # shown while this tab has lost control to another one (not only a toast)
            self.banner = gui.add_html("", order=0.5, visible=False)
            self.abort = gui.add_button(
                "ABORT → LAND",
                color="red",
                icon=viser.Icon.ALERT_TRIANGLE,
                order=1.0,
            )
        self._on(self.abort, lambda: self._send(RequestKind.ABORT, abort=True))

        with where.access:
            self.me = gui.add_html("", order=10.0)
            self.token: viser.GuiTextHandle | None = None
            self.unlock: viser.GuiButtonHandle | None = None
            if access.token_required:
                self.token = gui.add_text(
                    "Operator token", "", hint="unlocks the controls of this tab", order=11.0
                )
                self.unlock = gui.add_button("Unlock", icon=viser.Icon.LOCK_OPEN, order=12.0)
                self._on(self.unlock, lambda: self._unlock())
            self.take = gui.add_button("Take control", icon=viser.Icon.STEERING_WHEEL, order=13.0)
            self._on(self.take, lambda: self._take())
            self.release = gui.add_button("Release control", order=14.0)
            self._on(self.release, lambda: self._release())

        with where.flight:
            self.arm = gui.add_button("Arm", color="orange", order=20.0)
            self._on(self.arm, lambda: self._confirm_arm())
            self.disarm = gui.add_button("Disarm", order=21.0)
            self._on(self.disarm, lambda: self._confirm_disarm())
            self.height = gui.add_number(
                "Take-off height (m)", float(self.cfg.flight.takeoff_height_m), step=0.1, order=22.0
            )
            self.takeoff = gui.add_button("Take off", order=23.0, disabled=True)
            self._on(
                self.takeoff,
                lambda: self._send(RequestKind.TAKEOFF, {"height_m": _num(self.height)}),
            )
            # the latency excitation (issue 13 §6): a few degrees of roll in the hover until the
            # online video-latency estimate is confident (plans run it before engage by themselves)
            self.excite = gui.add_button("Measure latency", order=23.5, disabled=True)
            self._on(self.excite, lambda: self._send(RequestKind.EXCITE))
            self.engage = gui.add_button("Engage", color="green", order=24.0, disabled=True)
            self._on(
                self.engage,
                lambda: self._send(RequestKind.ENGAGE, override=bool(self.override.value)),
            )
            self.disengage = gui.add_button("Disengage", order=25.0)
            self._on(self.disengage, lambda: self._send(RequestKind.DISENGAGE))
            self.why = gui.add_html("", order=25.9)  # why the disabled buttons are
            self.result = gui.add_html("", order=26.0)

        with where.tuning:
            self.omega = gui.add_number("ω* (1/s)", float(w0), step=0.01, order=30.0)
            self.vstar = gui.add_number("v* (m/s)", float(v0), step=0.05, order=31.0)
            self.sp_check = gui.add_html("", order=32.0)
            self.apply_sp = gui.add_button("Apply set-points", order=33.0)
            self._on(
                self.apply_sp,
                lambda: self._send(
                    RequestKind.SET_SETPOINTS,
                    {"omega_star": _num(self.omega), "v_star_mps": _num(self.vstar)},
                ),
            )
            self.kp = gui.add_number("kP", float(kp0), step=0.1, order=34.0)
            self.kd = gui.add_number("kD", float(kd0), step=0.05, order=35.0)
            self.region = gui.add_html("", order=36.0)
            self.override = gui.add_checkbox(
                "Expert: allow outside (23)",
                False,
                order=37.0,
                hint="accept gains outside region (23) (override)",
            )
            self.apply_gains = gui.add_button("Apply gains", order=38.0)
            self.why_tuning = gui.add_html("", order=38.5)
            self._on(
                self.apply_gains,
                lambda: self._send(
                    RequestKind.SET_GAINS,
                    {"kp": _num(self.kp), "kd": _num(self.kd)},
                    override=bool(self.override.value),
                ),
            )
        with where.messages:
            self.messages = TabMessages(gui, log, order=1.0)
            self.sound = FailsafeSound(client, gui, order=1.5)
        self._buttons = {
            "arm": self.arm, "disarm": self.disarm, "takeoff": self.takeoff, "excite": self.excite,
            "engage": self.engage,
            "disengage": self.disengage, "apply_sp": self.apply_sp, "apply_gains": self.apply_gains,
            "abort": self.abort, "take": self.take,
        }
        self._views: dict[str, ButtonView] = {}
        for h in (self.kp, self.kd, self.override):
            self._on(h, self._update_region, update=True)
        self._on(self.override, lambda: self.refresh_buttons(self.app.snapshot()), update=True)
        for h in (self.omega, self.vstar):
            self._on(h, self._update_setpoints, update=True)
        self._update_region()
        self._update_setpoints()
        self.refresh_access()

    def _on(self, handle: Any, fn: Callable[[], object], *, update: bool = False) -> None:
        """Register ``fn`` for clicks (or edits) coming from this tab's own connection only."""

        def cb(event: Any) -> None:
            if event.client_id != self.cid:  # defence in depth: viser scopes them already
                log.warning("tab #%d: event from client %s ignored", self.cid, event.client_id)
                return
            fn()

        (handle.on_update if update else handle.on_click)(cb)

    # --- readiness ----------------------------------------------------------------------------

    def refresh_buttons(self, s: AppSnapshot | None) -> None:
        """Every control disabled, with the reason as its hint, while it cannot apply: the tab's
        access, the state, the readiness (:func:`web.buttons.buttons_view`); only what changed is
        sent."""
        a = self.access
        level = (Access.WATCH if not a.unlocked(self.cid)
                 else Access.CONTROL if a.controller == self.cid else Access.UNLOCKED)
        views = buttons_view(s, level, a.controller, bool(self.override.value))
        with self._lock:
            old, self._views = self._views, views
        for name, new in views.items():
            handle, was = self._buttons[name], old.get(name)
            if was is None or new.disabled != was.disabled:
                handle.disabled = new.disabled
            if was is None or new.hint != was.hint:
                handle.hint = new.hint
        if views != old:
            self.why.content = reasons_html(views, FLIGHT, "why-disabled")
            self.why_tuning.content = reasons_html(views, TUNING, "why-disabled-tuning")
        self.messages.refresh()

    def handover_seen(self, h: Handover) -> None:
        """The banner: shown when another tab took control from this one, until it is back."""
        if h.old == self.cid and h.new not in (None, self.cid):
            s = self.app.snapshot()
            when = rel_time(s.t_s, s) if s is not None else time.strftime("%H:%M:%S")
            self.banner.content = (
                f"<div data-testid='lost-control' style='background:{RED};color:white;"
                f"border-radius:4px;padding:4px 8px;font-weight:600'>CONTROL LOST at {when}: "
                f"{escape(h.reason)}. This tab no longer sends controls (Abort still works); "
                "press 'Take control' to take it back.</div>")
            self.banner.visible = True
        elif h.new == self.cid:
            self.banner.visible = False

    # --- access -----------------------------------------------------------------------------------

    def refresh_access(self) -> None:
        a = self.access
        ctl = a.controller
        if not a.unlocked(self.cid):
            text = badge("WATCH ONLY", GREY, "access") + (
                " enter the operator token, or open the URL with the token the ground station"
                " printed, to unlock"
            )
        elif ctl == self.cid:
            text = badge("IN CONTROL", GREEN, "access") + " this tab sends the controls"
        else:
            who = "nobody" if ctl is None else f"tab #{ctl}"
            text = badge("UNLOCKED", AMBER, "access") + f" control: {who}; Abort works from here"
        self.me.content = f"<div>tab #{self.cid}: {text}</div>"
        mine = ctl == self.cid
        self.take.visible = not mine
        self.release.visible = mine
        if self.unlock is not None and self.token is not None:
            locked = not a.unlocked(self.cid)
            self.unlock.visible = locked
            self.token.visible = locked
        self.refresh_buttons(self.app.snapshot())

    def _unlock(self) -> None:
        assert self.token is not None
        ok, msg, h = self.access.unlock(self.cid, str(self.token.value))
        self.token.value = ""  # type: ignore[misc]  # viser types the setter on a private base only
        self._show("unlock", RequestResult(ok, msg))
        self.refresh_access()
        if h is not None:
            self.on_handover(h)

    def _take(self) -> None:
        ok, msg, h = self.access.take_control(self.cid)
        self._show("take control", RequestResult(ok, msg))
        if h is not None:
            self.on_handover(h)
        self.refresh_access()

    def _release(self) -> None:
        h = self.access.release(self.cid)
        if h is not None:
            self.on_handover(h)
        self.refresh_access()

    # --- requests -------------------------------------------------------------------------------

    def _send(
        self,
        kind: RequestKind,
        values: dict[str, float] | None = None,
        override: bool = False,
        *,
        abort: bool = False,
    ) -> RequestResult:
        why = self.access.may_abort(self.cid) if abort else self.access.may_control(self.cid)
        if why:
            res = RequestResult(False, why)
        else:
            try:
                res = self.app.request(
                    Request(kind, dict(values or {}), override, source=f"web:{self.cid}")
                )
            except Exception as exc:  # the page must say so, not hang
                log.exception("request %s failed", kind.value)
                res = RequestResult(False, f"{type(exc).__name__}: {exc}")
        self._show(kind.value, res)
        return res

    def _show(self, what: str, res: RequestResult) -> None:
        with self._lock:
            self.results.append((what, res))
            del self.results[:-20]
        colour = GREEN if res.accepted else RED
        word = "accepted" if res.accepted else "refused"
        s = self.app.snapshot()
        self.log.add(Entry(rel_time(s.t_s, s) if s is not None else time.strftime("%H:%M:%S"),
                           INFO if res.accepted else WARNING, f"tab #{self.cid}",
                           f"{what} {word}: {res.reason}"))
        self.result.content = (
            f"<div data-testid='result'>{badge(word, colour)} <b>{escape(what)}</b>: "
            f"{escape(res.reason)}</div>"
        )
        self.client.add_notification(
            f"{what}: {word}",
            res.reason or word,
            auto_close_seconds=6.0,
            color="green" if res.accepted else "red",
        )

    def _confirm(
        self,
        title: str,
        body: str,
        confirm: str,
        action: Callable[[], object],
        extra: Callable[[], None] | None = None,
    ) -> None:
        gui = self.client.gui
        with gui.add_modal(title) as modal:
            gui.add_markdown(body)
            if extra is not None:
                extra()
            ok = gui.add_button(confirm, color="red")
            cancel = gui.add_button("Cancel")

        def _ok(_e: Any) -> None:
            modal.close()
            action()

        ok.on_click(_ok)
        cancel.on_click(lambda _e: modal.close())

    def _confirm_arm(self) -> None:
        why = self.access.may_control(self.cid)
        if why:
            self._show(RequestKind.ARM.value, RequestResult(False, why))
            return
        self._confirm(
            "Arm the vehicle?",
            "The motors will start. Keep clear of the propellers.",
            "Confirm arm",
            lambda: self._send(RequestKind.ARM),
        )

    def _confirm_disarm(self) -> None:
        why = self.access.may_control(self.cid)
        if why:
            self._show(RequestKind.DISARM.value, RequestResult(False, why))
            return
        force: list[Any] = []

        def extra() -> None:
            force.append(self.client.gui.add_checkbox("Force (even airborne)", False))

        self._confirm(
            "Disarm the vehicle?",
            "The motors stop at once: airborne, the vehicle falls.",
            "Confirm disarm",
            lambda: self._send(RequestKind.DISARM, override=bool(force and force[0].value)),
            extra,
        )

    # --- live checks of the edits ---------------------------------------------------------------

    def _update_region(self) -> None:
        override = bool(self.override.value) or self.cfg.control.allow_outside_region
        self.region.content = edits.region_html(self.cfg, _num(self.kp), _num(self.kd), override)

    def _update_setpoints(self) -> None:
        self.sp_check.content = edits.setpoints_html(_num(self.omega), _num(self.vstar))
