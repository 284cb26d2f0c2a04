"""The audible failsafe alert (issue 14 §4, optional): per tab, off by default.

A checkbox "Sound on failsafes" in the tab's Messages folder; while it is ticked, every failsafe
notice to that tab also plays a short falling two-tone beep in the page (WebAudio). viser 1.1.1 has
no audio element, but it can run a script in a page (:func:`web._viser_infra.run_javascript`).

Browsers let a page make sound only after the user has interacted with it: ticking the box is that
interaction, and it plays one short beep at once, so the operator hears that the alert works (and
how loud it is) before it matters. The page counts the beeps it played in
``document.body.dataset``: ``gsAlerts`` (failsafes) and ``gsAlertChecks`` (the box ticked); the
browser tests read them, and ``window.__gsAudio.state`` (``running`` once sound is allowed).
"""

from __future__ import annotations

import logging
from typing import Any

from web._viser_infra import run_javascript

log = logging.getLogger(__name__)

FAILSAFE_TONES = ((880.0, 0.0), (660.0, 0.25))
"""(frequency Hz, start s) of the failsafe beep: high then low"""
CHECK_TONES = ((660.0, 0.0),)
"""the beep when the box is ticked"""
BEEP_S = 0.2
VOLUME = 0.25


def tone_js(tones: tuple[tuple[float, float], ...], *, beep_s: float = BEEP_S,
            volume: float = VOLUME, counter: str = "gsAlerts") -> str:
    """A page script playing ``tones`` (square waves of ``beep_s`` with a short fade in and out)
    on the tab's one AudioContext (made on first use), adding one to ``document.body.dataset``
    [``counter``] (a name of letters)."""
    if not counter.isalpha():
        raise ValueError(f"counter must be a name of letters, got {counter!r}")
    if not 0.0 < volume <= 1.0:
        raise ValueError(f"alert volume must be in (0, 1], got {volume}")
    if not 0.02 < beep_s <= 2.0:
        raise ValueError(f"beep length must be in (0.02, 2] s, got {beep_s}")
    if not tones or any(not (20.0 <= f <= 20000.0 and 0.0 <= t <= 5.0) for f, t in tones):
        raise ValueError(f"tones must be (20..20000 Hz, 0..5 s), got {tones}")
    beeps = "".join(f"beep({t:.3f}, {f:.1f});" for f, t in tones)
    return (
        "const w = window; const AC = w.AudioContext || w.webkitAudioContext; "
        "if (!AC) return; "
        "const ctx = w.__gsAudio || (w.__gsAudio = new AC()); "
        "if (ctx.state === 'suspended') ctx.resume(); "
        "const t0 = ctx.currentTime + 0.02; "
        "const beep = (dt, f) => { const o = ctx.createOscillator(), g = ctx.createGain(); "
        "const t = t0 + dt; o.type = 'square'; o.frequency.value = f; "
        "g.gain.setValueAtTime(0.0001, t); "
        f"g.gain.exponentialRampToValueAtTime({volume:.3f}, t + 0.01); "
        f"g.gain.exponentialRampToValueAtTime(0.0001, t + {beep_s:.3f}); "
        f"o.connect(g); g.connect(ctx.destination); o.start(t); o.stop(t + {beep_s + 0.02:.3f}); }}; "
        f"{beeps} const b = document.body; "
        f"b.dataset.{counter} = String(Number(b.dataset.{counter} || 0) + 1);"
    )


class FailsafeSound:
    """One tab's checkbox and its beeps. :meth:`failsafe` is called with every failsafe notice."""

    def __init__(self, client: Any, gui: Any, order: float) -> None:
        self.client = client
        self.played = 0
        """failsafe beeps sent to this tab"""
        self.box = gui.add_checkbox(
            "Sound on failsafes", False, order=order,
            hint="this tab beeps when a failsafe fires (one beep now to check the volume)")
        self.box.on_update(lambda _e: self._toggled())

    @property
    def on(self) -> bool:
        return bool(self.box.value)

    def _toggled(self) -> None:
        if self.on:
            run_javascript(self.client, tone_js(CHECK_TONES, counter="gsAlertChecks"))

    def failsafe(self) -> bool:
        """Beep in this tab if its box is ticked; True when it did."""
        if not self.on:
            return False
        run_javascript(self.client, tone_js(FAILSAFE_TONES))
        self.played += 1
        return True


def failsafe_notice(tab: Any, title: str, body: str) -> None:
    """A failsafe in one tab (a :class:`web.controls.TabControls`): the red notification, and the
    beep if the tab asked for it."""
    tab.client.add_notification(title, body, auto_close_seconds=20.0, color="red")
    tab.sound.failsafe()
