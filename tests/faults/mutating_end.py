"""A lockstep form of the UDP fault proxy's mutation flood: wraps the ground station's end of the
in-memory pipe to the simulated vehicle and, after each genuine frame it reads, adds mutated
copies of it (:class:`drivers.faults.mutate.Mutator`: bit flips, truncation, wrong CRC, wrong ids,
absurd values) at ``rate_hz`` of the injected (simulated) clock; every attitude target the ground
station writes is checked against the output gate's promise, as the proxy does. Deterministic:
same seed, same flood, same flight."""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable, Iterator

from drivers.faults.mutate import Mutator, target_violations
from drivers.mavlink.codec import MavCodec, mav
from drivers.transport import PipeEnd


def frames(data: bytes) -> Iterator[bytes]:
    """The whole MAVLink 2 frames in ``data`` (the vehicle's stream), in order."""
    i = 0
    while i + 12 <= len(data):
        if data[i] != mav.PROTOCOL_MARKER_V2:
            i += 1
            continue
        n = 12 + data[i + 1] + (13 if data[i + 2] & mav.MAVLINK_IFLAG_SIGNED else 0)
        yield data[i:i + n]
        i += n


class MutatingEnd:
    """The ground's pipe end with a flood of mutated frames mixed into what it reads."""

    def __init__(self, inner: PipeEnd, now: Callable[[], float], rate_hz: float, seed: int = 0,
                 tilt_max_deg: float = 25.0) -> None:
        self.inner = inner
        self.now = now
        self.rate_hz = rate_hz
        self.mutator = Mutator(seed)
        self.injected: Counter[str] = Counter()
        self._t0: float | None = None
        self.tilt_max_rad = math.radians(tilt_max_deg)
        self._check = MavCodec(255, 0)
        self.targets = 0
        self.invalid_targets: list[tuple[str, ...]] = []
        """what the ground station wrote: every SET_ATTITUDE_TARGET checked (the output gate)"""
        self.active = True
        """False: a plain pipe end (the flood waits, e.g. until the vehicle is armed)"""

    @property
    def url(self) -> str:
        return f"mutating:{self.inner.url}"

    def read(self) -> bytes:
        data = self.inner.read()
        if not data or not self.active:
            return data
        now = self.now()
        self._t0 = now if self._t0 is None else self._t0
        out = bytearray()
        for f in frames(data):
            out += f
            due = int((now - self._t0) * self.rate_hz) + 1 - sum(self.injected.values())
            for _ in range(max(0, due)):
                m = self.mutator.mutate(f) or self.mutator.mutate(f, "bitflip")
                if m is not None:
                    self.injected[m[0]] += 1
                    out += m[1]
        return bytes(out)

    def write(self, data: bytes) -> None:
        for m in self._check.decode(data):
            if m.get_type() == "SET_ATTITUDE_TARGET":
                self.targets += 1
                v = target_violations(m, self.tilt_max_rad)
                if v:
                    self.invalid_targets.append(v)
        self.inner.write(data)

    def wait(self, timeout_s: float) -> bool:
        return self.inner.wait(timeout_s)

    def close(self) -> None:
        self.inner.close()
