"""In-process video source for lockstep simulation (groundstation.ports.VideoSource).

The runner's ``frame_sink`` feeds :meth:`InProcessVideoSource.push` with every delivered
:class:`~drivers.sim.world.SimFrame`; the flight code reads it through the same VideoSource protocol
as a real camera. Time is simulated: a frame arrives at its delivery time ``t_deliver_s``, and
:meth:`wait` advances the simulation through the ``advance(dt_s)`` callable until a newer frame has
arrived or ``timeout_s`` of simulated time has passed (no sleeping, no threads).
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable

from groundstation.ports import VideoFrame, VideoHealth


class InProcessVideoSource:
    """Latest-frame video source on simulated time."""

    def __init__(self, advance: Callable[[float], None] | None = None,
                 now: Callable[[], float] | None = None, *, step_s: float = 0.0025,
                 stall_s: float = 0.3) -> None:
        """``advance(dt_s)`` steps the simulation (and so delivers frames through :meth:`push`);
        ``now()`` is the simulated time (default: the newest delivery time seen)."""
        self._advance = advance
        self._now = now
        self.step_s = step_s
        self.stall_s = stall_s
        self._lock = threading.Lock()
        self._latest: VideoFrame | None = None
        self._times: deque[float] = deque(maxlen=50)
        self._frames = 0
        self._dropped = 0
        self._stalls = 0
        self._last_seq = -1
        self._started = False

    # --- feeding ---------------------------------------------------------------------------

    def push(self, frame: object) -> None:
        """Accept a SimFrame (the runner's frame_sink). Sequence gaps count as dropped frames."""
        seq = int(frame.seq)  # type: ignore[attr-defined]
        t = float(frame.t_deliver_s)  # type: ignore[attr-defined]
        vf = VideoFrame(seq=seq, t_recv_s=t, image=frame.image)  # type: ignore[attr-defined]
        with self._lock:
            if seq <= self._last_seq:
                return
            if self._last_seq >= 0 and seq > self._last_seq + 1:
                self._dropped += seq - self._last_seq - 1
            if self._times and t - self._times[-1] > self.stall_s:
                self._stalls += 1
            self._last_seq = seq
            self._latest = vf
            self._times.append(t)
            self._frames += 1

    __call__ = push

    # --- VideoSource ---------------------------------------------------------------------------

    def start(self) -> None:
        self._started = True

    def stop(self) -> None:
        self._started = False

    def latest(self, after_seq: int = -1) -> VideoFrame | None:
        with self._lock:
            f = self._latest
        return f if f is not None and f.seq > after_seq else None

    def wait(self, after_seq: int, timeout_s: float) -> VideoFrame | None:
        f = self.latest(after_seq)
        if f is not None or self._advance is None:
            return f
        waited = 0.0
        while waited < timeout_s - 1e-12:
            dt = min(self.step_s, timeout_s - waited)
            self._advance(dt)
            waited += dt
            f = self.latest(after_seq)
            if f is not None:
                return f
        return None

    def _t_now(self) -> float:
        if self._now is not None:
            return float(self._now())
        with self._lock:
            return self._times[-1] if self._times else 0.0

    def health(self) -> VideoHealth:
        now = self._t_now()
        with self._lock:
            times = list(self._times)
            span = times[-1] - times[0] if len(times) > 1 else 0.0
            fps = (len(times) - 1) / span if span > 0 else 0.0
            age = now - times[-1] if times else float("inf")
            return VideoHealth(t_s=now, fps=fps, frames=self._frames, dropped=self._dropped,
                               stalls=self._stalls, reconnects=0, last_frame_age_s=age,
                               connected=self._started)
