"""What a mutated datagram costs the ground station's MAVLink decoder (issue 12 §8).

1000 ATTITUDE frames, each mutated once by the fault campaign's mutator (drivers/faults/mutate.py),
decoded one datagram at a time by ``MavCodec.decode_datagram``; the valid frames as the baseline,
side by side. Prints the median over 5 rounds of the time per datagram, per kind.

    python benchmarks/bench_mutated_decode.py
"""

from __future__ import annotations

import statistics
import time

from drivers.faults.mutate import KINDS, Mutator
from drivers.mavlink.codec import MavCodec


def main() -> None:
    vehicle = MavCodec(1, 1)
    frames = [vehicle.encode("attitude", k, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0) for k in range(1000)]
    mut = Mutator(seed=1)
    mutated = [m for m in (mut.mutate(f) for f in frames) if m is not None]
    sets = {kind: [b for k, b in mutated if k == kind] for kind in KINDS}
    sets["valid (baseline)"] = frames
    ground = MavCodec(255, 190)
    print(f"{'datagrams':<18} {'n':>5} {'µs each (median of 5)':>22} {'ratio to valid':>15}")
    results = {}
    for name, data in sets.items():
        rounds = []
        for _ in range(5):
            t = time.perf_counter()
            for b in data:
                ground.decode_datagram(b)
            rounds.append((time.perf_counter() - t) / len(data))
        results[name] = statistics.median(rounds)
    base = results["valid (baseline)"]
    for name, data in sets.items():
        print(f"{name:<18} {len(data):>5} {results[name] * 1e6:>22.1f} {results[name] / base:>15.2f}")


if __name__ == "__main__":
    main()
