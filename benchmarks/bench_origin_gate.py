"""Cost of the dashboard's Origin/Host gate (web/origin.py, web/_viser_infra.py) on a bare viser
server over loopback: the policy check per request, server start-up with and without the gate, and
50 WebSocket upgrades from a foreign and from our own origin (403 vs 101) with their round trips.

    PYTHONPATH=$PWD python benchmarks/bench_origin_gate.py
"""

from __future__ import annotations

import asyncio
import logging
import statistics
import time
import timeit

import viser
from websockets.asyncio.client import connect
from websockets.datastructures import Headers
from websockets.exceptions import InvalidStatus
from websockets.typing import Origin, Subprotocol

from web._viser_infra import start_guarded_server
from web.origin import GateStats, OriginPolicy, make_gate, own_names

N_CHECKS = 100_000
N_UPGRADES = 50


async def _upgrade(port: int, origin: str) -> tuple[int, float]:
    t = time.perf_counter()
    try:
        async with connect(
            f"ws://127.0.0.1:{port}/",
            subprotocols=[Subprotocol(f"viser-v{viser.__version__}")],
            origin=Origin(origin),
            open_timeout=30,
        ):
            code = 101
    except InvalidStatus as e:
        code = e.response.status_code
    return code, (time.perf_counter() - t) * 1e3


def main() -> None:
    logging.getLogger("web.origin").setLevel(logging.ERROR)
    pol = OriginPolicy(own_names("127.0.0.1"), port=8080)
    h = Headers([("Host", "127.0.0.1:8080"), ("Origin", "http://127.0.0.1:8080")])
    per_call = timeit.timeit(lambda: pol.check(h, "127.0.0.1"), number=N_CHECKS) / N_CHECKS
    print(f"OriginPolicy.check (own origin): {per_call * 1e6:.1f} us per request")

    stats = GateStats()
    gate = make_gate(pol, lambda ip, t: (False, "no"), "c", "s", stats)
    plain_ms, guarded_ms = [], []
    for _ in range(3):
        t0 = time.perf_counter()
        viser.ViserServer(host="127.0.0.1", port=0, verbose=False).stop()
        t1 = time.perf_counter()
        start_guarded_server(gate, host="127.0.0.1", port=0, verbose=False).stop()
        plain_ms.append((t1 - t0) * 1e3)
        guarded_ms.append((time.perf_counter() - t1) * 1e3)
    print(
        f"start+stop: plain ViserServer {statistics.median(plain_ms):.0f} ms, "
        f"guarded {statistics.median(guarded_ms):.0f} ms (median of 3)"
    )

    server = start_guarded_server(gate, host="127.0.0.1", port=0, verbose=False)
    pol.port = server.get_port()
    try:
        for origin in ("http://evil.example", f"http://127.0.0.1:{pol.port}"):
            res = [asyncio.run(_upgrade(pol.port, origin)) for _ in range(N_UPGRADES)]
            ms = sorted(m for _, m in res)
            print(
                f"{origin}: {N_UPGRADES} upgrades -> HTTP {sorted({c for c, _ in res})}, "
                f"median {statistics.median(ms):.1f} ms, max {ms[-1]:.1f} ms"
            )
        print(f"refused by the gate: {stats.refused}")
    finally:
        server.stop()


if __name__ == "__main__":
    main()
