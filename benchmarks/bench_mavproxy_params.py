"""MAVProxy as the second ground station on `groundstation world`: how long after it detects the
vehicle it has all the parameters (it tries MAVFTP's @PARAM/param.pck first, then
PARAM_REQUEST_LIST), and by which path.

Run: .venv/bin/python benchmarks/bench_mavproxy_params.py [--runs N]
Needs MAVProxy (PyPI ``mavproxy``) in the same environment; real time, so a loaded machine adds
its delays. Prints each run and the median.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = int(s.getsockname()[1])
    s.close()
    return port


def one_run(mavproxy: str) -> tuple[float | None, str]:
    port = _free_udp_port()
    env = dict(os.environ, PYTHONUNBUFFERED="1", PYTHONPATH=str(ROOT))
    world = subprocess.Popen(
        [sys.executable, "-m", "groundstation.cli", "world", "--scenario", "flat", "--duration",
         "60", "--video-port", "0", "--mavlink", f"udpin:127.0.0.1:{port}", "--status-every", "0",
         "--set", "sim.camera.rate_hz=1"],
        cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    state = tempfile.mkdtemp(prefix="mavproxy-")
    try:
        while (line := world.stdout.readline() if world.stdout else "") and \
                not line.startswith("video:"):
            pass
        mp = subprocess.Popen(
            [sys.executable, "-u", mavproxy, f"--master=udpout:127.0.0.1:{port}",
             "--non-interactive", f"--state-basedir={state}"],
            cwd=state, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        t_detect = None
        try:
            deadline = time.monotonic() + 40.0
            while time.monotonic() < deadline and mp.stdout is not None:
                line = mp.stdout.readline()
                if not line:
                    break
                if "Detected vehicle" in line and t_detect is None:
                    t_detect = time.monotonic()
                m = re.search(r"Received (\d+) parameters( \(ftp\))?", line)
                if m and t_detect is not None:
                    how = "MAVFTP" if m.group(2) else "PARAM_REQUEST_LIST"
                    return time.monotonic() - t_detect, f"{m.group(1)} parameters by {how}"
            return None, "no parameters within 40 s"
        finally:
            mp.terminate()
            mp.wait(10)
    finally:
        world.terminate()
        world.wait(10)
        shutil.rmtree(state, ignore_errors=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--runs", type=int, default=3)
    args = ap.parse_args()
    mavproxy = shutil.which("mavproxy.py", path=str(Path(sys.executable).parent))
    if mavproxy is None:
        print("MAVProxy is not installed in this environment (pip install mavproxy)")
        return
    times = []
    for i in range(args.runs):
        dt, what = one_run(mavproxy)
        print(f"run {i + 1}: {what}" + ("" if dt is None else f", {dt:.2f} s after detection"))
        if dt is not None:
            times.append(dt)
    if times:
        print(f"median {statistics.median(times):.2f} s over {len(times)} runs")


if __name__ == "__main__":
    main()
