"""Vehicle clock → ground clock: TIMESYNC offset and round-trip time, jitter filtering, reboots.

Convention: ``t_ground = t_vehicle + offset_s`` (seconds; vehicle time = time since its boot).

Two sources, best first:

1. TIMESYNC exchanges. We send ``(tc1 = 0, ts1 = our time, ns)``; the autopilot answers with
   ``tc1 = its time (ns)`` and our ``ts1`` (ArduPilot and PX4 both do; shared/MAVLINK.md). With the
   reply received at ``t_r``: ``rtt = t_r - ts1`` and, assuming symmetric delays, ``offset = (ts1 +
   t_r)/2 - tc1``. Of the last ``window`` samples the lowest-RTT ones carry the least queueing
   jitter; the offset is the median of the samples within 20 % (+0.2 ms) of the best RTT.
   Every reply bounds the true offset to ``offset ± rtt/2`` (the vehicle read its clock between
   our send and our receive), so a reply whose bound is disjoint from the estimate's (by more than
   ``STEP_MARGIN_S``) proves that the vehicle's clock stepped: the older replies that disagree with
   it are dropped and the estimate follows at once (``clock_steps`` counts it). Kept, the lowest-RTT old
   replies held the old offset for up to ``window`` replies: a simulator that fell behind real time
   (its clock a quarter-second behind at each slip) had its attitude stamped 0.3-1.8 s in the past
   and the flow went ``no_attitude`` (issue 14 §6). A jump beyond ``reboot_backjump_s`` is a reboot
   (below).
   A vehicle clock that runs at another rate than ours (a simulator behind real time: ArduPilot
   SITL at half speed on a saturated machine; never a real crystal, off by < 1e-4) moves the
   offset between replies: held constant, its stamps fell up to 0.5 s behind before each reply
   stepped them forward, and the attitude history got a gap the flow could not cross
   (``no_attitude``, then the flow-quality failsafe). So the rate of the offset is fitted over
   the replies of the last ``DRIFT_WINDOW_S``: an offset that moved one way beyond ``DRIFT_MIN``
   per second, in at least two steps each beyond the replies' own uncertainty and none provably
   back (one step of the clock is no drift), is a drift, and the offset is extrapolated from
   the newest reply at that rate (for up to ``DRIFT_HORIZON_S``); the link asks for TIMESYNC
   more often while it lasts (``drifting``).
2. Before the first reply: the lower envelope of ``t_recv - t_vehicle`` over recent telemetry
   (the fastest message bounds the transport delay), so ``t_meas <= t_recv`` always.

Every stamped message goes through :meth:`ClockSync.stamp`: its vehicle time must not go backwards
per stream. A small step back is an out-of-order sample (dropped, counted); a step back of more
than ``reboot_backjump_s`` is a vehicle reboot once the next sample agrees with it (its vehicle
time advanced, as the ground's, since the first): then all estimates restart and ``reboots``
counts it; likewise a TIMESYNC reply whose offset jumped and whose vehicle time went back (before
the last reply's). An offset that jumped while the vehicle time went on (the vehicle's clock stood
still or leapt ahead: a stalled simulator, a clock stepped by its owner) is no reboot: two agreeing
replies restart the TIMESYNC estimate only, counted in ``clock_steps``; the samples per stream
keep their order (a simulator stalled under load once passed for a reboot: clock sync and every
stream restarted, mid-flight). A lone sample far back, or one that
would be more than ``reboot_backjump_s`` in the ground's future, is dropped and counted
(``false_jumps``): one corrupted or forged frame with a valid checksum must not pass for a reboot
(it did, 311 times for 1112 such frames in the fault-injection campaign, each restarting the
clock sync and re-requesting every stream).
Pure logic, no clock reads: the caller passes every time.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class TimesyncSample:
    offset_s: float
    rtt_s: float
    t_recv_s: float


STEP_MARGIN_S = 1e-3
"""two TIMESYNC bounds this far apart disagree (a real clock drifts ~0.05 ms/s; replies come ~1 Hz)"""


DRIFT_MIN = 2e-3
"""an offset rate (s/s) below this is no drift: a real crystal is off by less than 1e-4"""
DRIFT_WINDOW_S = 4.0
"""the replies the offset's rate is fitted over"""
DRIFT_HORIZON_S = 2.0
"""the offset is extrapolated at its rate for at most this long after the newest reply"""


class ClockSync:
    def __init__(self, window: int = 16, reboot_backjump_s: float = 1.0,
                 passive_window: int = 200, max_rtt_s: float = 1.0):
        self._window = window
        self._backjump = reboot_backjump_s
        self._max_rtt = max_rtt_s
        self._samples: deque[TimesyncSample] = deque(maxlen=window)
        self._passive: deque[float] = deque(maxlen=passive_window)
        self._passive_min: float | None = None
        self._last_t: dict[str, float] = {}
        self._pending: dict[int, float] = {}
        self._reboot_candidate: tuple[float, float] | None = None
        """(vehicle time, ground receive time) of a sample far back, waiting for a second one"""
        self._jump_candidate: tuple[float, float] | None = None
        """(offset, vehicle time) of a TIMESYNC reply far from the estimate, waiting for a second"""
        self._last_tc1_s: float | None = None
        """vehicle time of the last TIMESYNC reply taken"""
        self._offset: float | None = None
        self._rtt: float | None = None
        self._recent: deque[TimesyncSample] = deque(maxlen=24)
        """the replies taken, newest last, for the offset's rate"""
        self._rate = 0.0
        """d offset / d t_ground (s/s) while drifting, else 0"""
        self.reboots = 0
        self.out_of_order = 0
        self.future_clamped = 0
        self.stale_replies = 0
        self.false_jumps = 0
        self.clock_steps = 0
        """TIMESYNC replies that proved a clock step, not a reboot: the estimate followed"""

    # --- TIMESYNC -----------------------------------------------------------------------------

    def request(self, t_ground_s: float) -> int:
        """``ts1`` (ns) for a TIMESYNC request sent now; remembered to match the reply."""
        ts1 = int(round(t_ground_s * 1e9))
        self._pending[ts1] = t_ground_s
        if len(self._pending) > 64:
            for k in sorted(self._pending)[:-32]:
                del self._pending[k]
        return ts1

    def on_reply(self, tc1_ns: int, ts1_ns: int, t_recv_s: float) -> bool:
        """A TIMESYNC answer; False when it matches no request of ours (or is unusable)."""
        t_sent = self._pending.pop(int(ts1_ns), None)
        if t_sent is None or tc1_ns <= 0:
            self.stale_replies += 1
            return False
        rtt = t_recv_s - t_sent
        if not 0.0 <= rtt <= self._max_rtt:
            self.stale_replies += 1
            return False
        t_vehicle = tc1_ns * 1e-9
        offset = 0.5 * (t_sent + t_recv_s) - t_vehicle
        if self._offset is not None and abs(offset - self._offset) > self._backjump + rtt:
            # the vehicle clock jumped (a reboot, or a replaced vehicle) if the next reply agrees
            # and its vehicle time advanced; else this one was a bad frame that happened to answer
            # our request (two forged replies with one absurd tc1, a second apart, agree on the
            # offset within the tolerance too: the 100000-mutated-frames flood once made a
            # "reboot" of them when the kernel dropped both genuine replies)
            cand, self._jump_candidate = self._jump_candidate, (offset, t_vehicle)
            if cand is None or abs(offset - cand[0]) > self._backjump + rtt or t_vehicle <= cand[1]:
                self.false_jumps += 1
                return False
            if self._last_tc1_s is not None and cand[1] >= self._last_tc1_s:
                self._jump_candidate = None  # the vehicle's time went on: a step, not a reboot
                self._samples.clear()
                self._recent.clear()  # a step, not a rate
                self.clock_steps += 1
            else:
                self._restart()
                self.reboots += 1
        else:
            self._jump_candidate = None
            # the estimate is the median of replies up to 20 % (+0.2 ms) above the best RTT
            # (against the offset extrapolated to now while the vehicle's clock drifts)
            if self._offset is not None and self._rtt is not None and not self._agrees(
                    offset, rtt, self.offset_at(t_recv_s), self._rtt * 1.2 + 2e-4):
                kept = [s for s in self._samples if self._agrees(offset, rtt, s.offset_s, s.rtt_s)]
                self._samples.clear()
                self._samples.extend(kept)
                self.clock_steps += 1
        self._last_tc1_s = t_vehicle
        sample = TimesyncSample(offset, rtt, t_recv_s)
        self._samples.append(sample)
        self._recent.append(sample)
        self._update()
        self._fit_rate()
        if self._rate != 0.0:
            # a drifting offset: the newest reply holds, not the window's median (nor, once the
            # drift ends, the median of replies from while it lasted)
            self._samples.clear()
            self._samples.append(sample)
            self._offset, self._rtt = offset, rtt
        return True

    def _fit_rate(self) -> None:
        """The offset's rate over the recent replies, kept only when it is a drift: the offset
        moved one way across the window by more than ``DRIFT_MIN`` per second and more than the
        replies' own uncertainty, in at least two provable steps (one step of the clock is no
        drift) and never provably the other way."""
        self._rate = 0.0
        if len(self._recent) < 3:
            return
        t_new = self._recent[-1].t_recv_s
        pts = [s for s in self._recent if s.t_recv_s >= t_new - DRIFT_WINDOW_S]
        if len(pts) < 3:
            return
        span = pts[-1].t_recv_s - pts[0].t_recv_s
        net = pts[-1].offset_s - pts[0].offset_s
        if span < 0.5 or abs(net) < DRIFT_MIN * span \
                or abs(net) <= 0.5 * (pts[0].rtt_s + pts[-1].rtt_s) + STEP_MARGIN_S:
            return
        sign = 1.0 if net > 0 else -1.0
        proven = 0
        for a, b in zip(pts, pts[1:], strict=False):
            step = sign * (b.offset_s - a.offset_s)
            bound = 0.5 * (a.rtt_s + b.rtt_s) + STEP_MARGIN_S
            if step < -bound:
                return  # provably back the other way: no drift
            proven += step > bound
        if proven >= 2:
            # the rate now: the median slope of the newest replies (a drift that ends, or whose
            # rate changes with the machine's load, is followed within a few replies)
            last = pts[-5:]
            slopes = sorted((b.offset_s - a.offset_s) / (b.t_recv_s - a.t_recv_s)
                            for a, b in zip(last, last[1:], strict=False)
                            if b.t_recv_s > a.t_recv_s)
            rate = slopes[len(slopes) // 2] if slopes else net / span
            self._rate = rate if rate != 0.0 else sign * DRIFT_MIN

    @staticmethod
    def _agrees(offset_a: float, rtt_a: float, offset_b: float, rtt_b: float) -> bool:
        """True when the bounds ``offset ± rtt/2`` of two replies meet (within the margin)."""
        return abs(offset_a - offset_b) <= 0.5 * (rtt_a + rtt_b) + STEP_MARGIN_S

    def _update(self) -> None:
        if not self._samples:
            return
        best = min(s.rtt_s for s in self._samples)
        good = sorted(s.offset_s for s in self._samples if s.rtt_s <= best * 1.2 + 2e-4)
        self._offset = good[len(good) // 2]
        self._rtt = best

    # --- stamped messages ---------------------------------------------------------------------

    def stamp(self, stream: str, t_vehicle_s: float, t_recv_s: float) -> float | None:
        """Ground time of a sample measured at vehicle time ``t_vehicle_s`` and received at
        ``t_recv_s``; None when it must be dropped (out of order). May register a reboot."""
        last = self._last_t.get(stream)
        if last is not None and t_vehicle_s < last:
            if last - t_vehicle_s <= self._backjump:
                self.out_of_order += 1
                return None
            if not self._confirms_reboot(t_vehicle_s, t_recv_s):
                return None
            self._restart()
            self.reboots += 1
        elif self._in_future(t_vehicle_s, t_recv_s):
            self.false_jumps += 1
            return None
        else:
            self._reboot_candidate = None  # a sample on the old clock: the lone one was not a reboot
        self._last_t[stream] = t_vehicle_s
        lag = t_recv_s - t_vehicle_s
        self._passive.append(lag)
        if self._passive_min is None or lag < self._passive_min:
            self._passive_min = lag
        elif len(self._passive) == self._passive.maxlen and self._passive[0] == self._passive_min:
            self._passive_min = min(self._passive)
        if self._offset is not None:
            t_meas = t_vehicle_s + self.offset_at(t_recv_s)
        else:
            t_meas = t_vehicle_s + self.offset_s(t_recv_s - t_vehicle_s)
        if t_meas > t_recv_s:
            self.future_clamped += 1
            t_meas = t_recv_s
        return t_meas

    def _confirms_reboot(self, t_vehicle_s: float, t_recv_s: float) -> bool:
        """True when this far-back sample and the one just before it (no sample on the old clock
        in between) tell the same new vehicle clock, which has advanced since (two copies of one
        bad time do not make a reboot); else it becomes the candidate and is dropped."""
        cand = self._reboot_candidate
        if cand is not None:
            dv, dg = t_vehicle_s - cand[0], t_recv_s - cand[1]
            if 0.0 < dv <= dg + self._backjump and dg <= 2.0 * self._backjump + 1.0:
                self._reboot_candidate = None
                return True
        self._reboot_candidate = (t_vehicle_s, t_recv_s)
        self.false_jumps += 1
        return False

    def _in_future(self, t_vehicle_s: float, t_recv_s: float) -> bool:
        """A vehicle time that would put the sample well after its own arrival."""
        if self._offset is None and self._passive_min is None:
            return False
        return t_vehicle_s + self.offset_at(t_recv_s) > t_recv_s + self._backjump

    def _restart(self) -> None:
        self._reboot_candidate = None
        self._jump_candidate = None
        self._last_tc1_s = None
        self._samples.clear()
        self._passive.clear()
        self._passive_min = None
        self._last_t.clear()
        self._offset = None
        self._rtt = None
        self._recent.clear()
        self._rate = 0.0

    # --- results ------------------------------------------------------------------------------

    def offset_s(self, default: float = 0.0) -> float:
        """Current best offset (TIMESYNC, else the passive envelope, else ``default``)."""
        if self._offset is not None:
            return self._offset
        if self._passive_min is not None:
            return self._passive_min
        return default

    def offset_at(self, t_ground_s: float) -> float:
        """The offset at ground time ``t_ground_s``: while the vehicle's clock drifts, the newest
        reply's extrapolated at the fitted rate (up to ``DRIFT_HORIZON_S``); else
        :meth:`offset_s`."""
        if self._rate == 0.0 or not self._recent:
            return self.offset_s()
        last = self._recent[-1]
        return last.offset_s + self._rate * min(max(t_ground_s - last.t_recv_s, 0.0),
                                                DRIFT_HORIZON_S)

    @property
    def drift_rate(self) -> float:
        """d offset / d t_ground (s/s) while the vehicle's clock drifts, else 0.0 (``+0.5``: the
        vehicle's clock runs at half our rate)."""
        return self._rate

    @property
    def drifting(self) -> bool:
        return self._rate != 0.0

    @property
    def synced(self) -> bool:
        """True once a TIMESYNC reply gave an offset."""
        return self._offset is not None

    @property
    def offset(self) -> float | None:
        if self._offset is not None:
            return self._offset
        return self._passive_min

    @property
    def rtt_s(self) -> float | None:
        return self._rtt

    def to_ground(self, t_vehicle_s: float) -> float:
        return t_vehicle_s + self.offset_at(t_vehicle_s + self.offset_s())

    def to_vehicle(self, t_ground_s: float) -> float:
        return t_ground_s - self.offset_at(t_ground_s)
