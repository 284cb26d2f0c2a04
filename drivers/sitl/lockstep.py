"""Lock-step bookkeeping of SITL's frame_count (SIM_JSON.cpp: ``frame_counter``).

SITL sends one servo packet per frame and waits for the reply. What a packet means for the physics:

- ``STEP``: the next frame (``frame_count = last + 1``), or the first one: advance one physics step.
- ``GAP``: a larger jump (frames lost on the way): still one step (SITL's clock follows our
  timestamps, not its frame count), counted.
- ``RESEND``: the same frame_count again (SITL got no reply within ~1 s and resent it; or our reply
  was lost): do NOT step, answer with the last reply.
- ``RESTART``: a smaller frame_count: SITL restarted; reset the physics to its initial state, then
  step. (A late duplicate cannot be told apart from a restart by the count alone, but UDP on
  loopback does not reorder, and SITL never sends an older frame.)

Pure: a small state machine fed with frame counts.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass


class FrameKind(enum.Enum):
    STEP = "step"
    GAP = "gap"
    RESEND = "resend"
    RESTART = "restart"


@dataclass
class LockstepCounters:
    steps: int = 0
    gaps: int = 0
    frames_missed: int = 0
    resends: int = 0
    restarts: int = 0


class Lockstep:
    """Classifies each packet's frame_count; see the module docstring."""

    def __init__(self) -> None:
        self.last_frame: int | None = None
        self.counters = LockstepCounters()

    def classify(self, frame_count: int) -> FrameKind:
        last = self.last_frame
        c = self.counters
        if last is None or frame_count == last + 1:
            kind = FrameKind.STEP
            c.steps += 1
        elif frame_count == last:
            c.resends += 1
            return FrameKind.RESEND
        elif frame_count < last:
            kind = FrameKind.RESTART
            c.restarts += 1
        else:
            kind = FrameKind.GAP
            c.gaps += 1
            c.frames_missed += frame_count - last - 1
        self.last_frame = frame_count
        return kind

    def reset(self) -> None:
        self.last_frame = None
