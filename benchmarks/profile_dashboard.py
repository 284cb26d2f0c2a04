"""Where the dashboard's update thread spends its time: cProfile inside that thread, on the
real-time simulator with a connected flight on the ground (no browser), for ``seconds``.

Prints the thread's snapshots handled and CPU seconds, the wake-ups of viser's event loop (the
self-pipe writes of ``call_soon_threadsafe``, one per message queued outside ``server.atomic()``),
then the top functions by own time.

Run: nice -n 5 .venv/bin/python benchmarks/profile_dashboard.py [seconds]
"""

from __future__ import annotations

import cProfile
import logging
import pstats
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from groundstation.config import load_scenario  # noqa: E402
from tests.web.headless import open_sim_flight, wait_for  # noqa: E402
from web import start_dashboard  # noqa: E402
from web.dashboard import Dashboard  # noqa: E402

OUT = Path(tempfile.mkdtemp(prefix="gs-dashprof-")) / "dashboard.prof"


def main() -> None:
    seconds = float(sys.argv[1]) if len(sys.argv) > 1 else 25.0
    run = Dashboard._run

    def profiled(self: Dashboard) -> None:
        pr = cProfile.Profile()
        pr.enable()
        try:
            run(self)
        finally:
            pr.disable()
            pr.dump_stats(OUT)

    Dashboard._run = profiled  # type: ignore[method-assign]
    logging.basicConfig(level=logging.WARNING)
    cfg = load_scenario("paper-experiment")
    flight = open_sim_flight(cfg)
    try:
        wait_for(lambda: (s := flight.app.snapshot()) is not None and s.frame is not None, 60, "frames")
        d = start_dashboard(flight.app, cfg.web, port=0, token="profile")
        time.sleep(seconds)
        st = d.stats
        d.stop()
    finally:
        flight.stop()
    stats = pstats.Stats(str(OUT))
    wakes = sum(v[1] for k, v in stats.stats.items() if k[2] == "_write_to_self")  # type: ignore[attr-defined]
    print(f"{seconds:g} s: {st.snapshots} snapshots, {st.cpu_s:.2f} s CPU in the update thread "
          f"({st.cpu_s / max(st.snapshots, 1) * 1e3:.1f} ms each), {st.plot_updates} plot refreshes, "
          f"{st.images} images; {wakes} wake-ups of viser's event loop")
    stats.sort_stats("tottime").print_stats(15)


if __name__ == "__main__":
    main()
