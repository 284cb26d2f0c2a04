"""The latency excitation as the supervisor runs it: started by a request in HOVER (the plan's, or
the operator's from the dashboard), over once the online latency estimate is confident (at the
next zero of its sine), after ``flight.excite_duration_s``, or as soon as the flight leaves HOVER
(engage, land, a failsafe). The oscillation itself is pure (:mod:`groundstation.core.excitation`);
the commander adds its angle to the level hold's set-point (``CommandMode.EXCITE``)."""

from __future__ import annotations

from dataclasses import dataclass

from groundstation.core.excitation import ExcitationParams, angle_rad, end_time_s


@dataclass(frozen=True)
class ExcitationRun:
    t_start_s: float
    t_end_s: float
    ended: str
    """"confident", "duration" or why it was cut short ("left HOVER: ...")"""


class Excitation:
    def __init__(self, params: ExcitationParams) -> None:
        self.params = params
        self.runs: list[ExcitationRun] = []
        """the finished runs, in order"""
        self._t0: float | None = None
        self._t_end = 0.0
        self._why = "duration"

    @property
    def active(self) -> bool:
        return self._t0 is not None

    @property
    def t_start_s(self) -> float | None:
        return self._t0

    def start(self, t_s: float) -> None:
        """A new run from ``t_s`` (one already running goes on)."""
        if self._t0 is None:
            self._t0 = t_s
            self._t_end = t_s + self.params.last_s
            self._why = "duration"

    def update(self, t_s: float, measured_at_s: float | None, hovering: bool,
               state: str = "") -> bool:
        """Advance to ``t_s``: ``measured_at_s`` is when the latency in use was measured (a
        confident estimate; None: configured only); only one made during this run ends it.
        True while the run goes on."""
        t0 = self._t0
        if t0 is None:
            return False
        if not hovering:
            self._finish(t_s, f"left HOVER ({state})" if state else "left HOVER")
            return False
        if measured_at_s is not None and measured_at_s >= t0 and self._why == "duration":
            self._t_end = min(self._t_end, t0 + end_time_s(self.params, t_s - t0))
            self._why = "confident"
        if t_s >= self._t_end:
            self._finish(self._t_end, self._why)
            return False
        return True

    def angle_rad(self, t_s: float) -> float:
        """The oscillation's angle now (0 when no run is active)."""
        if self._t0 is None or t_s >= self._t_end:
            return 0.0
        return angle_rad(self.params, t_s - self._t0)

    def text(self, t_s: float) -> str:
        """A status line for the dashboard."""
        p = self.params
        if self._t0 is not None:
            return (f"running {t_s - self._t0:.1f} s of at most {p.last_s:.1f} s "
                    f"({p.axis.value}, rate {p.rate_rms_rad_s:.2f} rad/s RMS)")
        if self.runs:
            r = self.runs[-1]
            return f"done after {r.t_end_s - r.t_start_s:.1f} s: {r.ended}"
        return "not run"

    def _finish(self, t_s: float, why: str) -> None:
        assert self._t0 is not None
        self.runs.append(ExcitationRun(self._t0, t_s, why))
        self._t0 = None
