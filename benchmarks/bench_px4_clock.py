"""The PX4 driver's TIMESYNC clock offset against real PX4 SIH, per TIMESYNC period.

    PX4_SITL=/path/to/build/px4_sitl_default .venv/bin/python benchmarks/bench_px4_clock.py \
        [--periods 1.0 0.2] [--samples 40]

For each period: PX4 started on a free instance, Px4Link connected (``link.timesync_period_s``),
then every 0.5 s the driver's offset against the independent witness (``Px4Observer``: a line
through the lower envelope of ``t_recv - time_boot_ms`` on PX4's GCS link). Prints the median and
the largest |error| (ms) and the witness's drift of PX4's clock against the ground's (ms/s: SIH's
lockstep clock runs slow on a busy machine). The contract test allows 2 ms on loopback. Without
PX4_SITL it says so and exits 0 (``make bench`` runs every benchmark).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

from tests.links.px4rig import make_px4_sitl_rig


def run(period_s: float, samples: int) -> tuple[float, float, float]:
    r = make_px4_sitl_rig((f"link.timesync_period_s={period_s:g}",))
    try:
        r.link.connect(30.0)
        r.link.request_rates(r.cfg.link.rates_hz())
        time.sleep(4.0)  # the fast TIMESYNC burst after connecting, then the steady period
        errs, offs = [], []
        for _ in range(samples):
            time.sleep(0.5)
            h = r.link.health()
            true = r.true_clock_offset_s()
            errs.append(abs(h.clock_offset_s - true) * 1e3)
            offs.append((time.monotonic(), true))
        t, o = np.array(offs).T
        drift = float(np.polyfit(t - t[0], o, 1)[0]) * 1e3
        return float(np.median(errs)), float(np.max(errs)), drift
    finally:
        r.close()


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--periods", type=float, nargs="+", default=[1.0, 0.2])
    p.add_argument("--samples", type=int, default=40)
    args = p.parse_args()
    if not os.environ.get("PX4_SITL"):
        print("skipped: PX4_SITL is not set (a PX4 SITL build directory)")
        return 0
    print(f"{'period s':>9} {'median |err| ms':>16} {'max |err| ms':>13} {'PX4 clock drift ms/s':>21}")
    for period in args.periods:
        med, worst, drift = run(period, args.samples)
        print(f"{period:9.2f} {med:16.2f} {worst:13.2f} {drift:21.2f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
