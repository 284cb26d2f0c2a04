"""A UDP proxy on loopback between the vehicle and the ground station, with faults.

The ground station talks to the proxy's port (``udpout:127.0.0.1:PORT``) as if it were the vehicle;
the proxy talks to the vehicle's port. Both directions can lose, duplicate and reorder datagrams
and go through burst outages. From the vehicle to the ground it can also inject mutated frames
(:mod:`drivers.faults.mutate`), make the vehicle's clock jump back (a reboot as the ground sees it:
``time_boot_ms``, ``time_usec`` and TIMESYNC restart near zero), let a second autopilot (another
system id) and a spoofer (the vehicle's ids, from another source port) send HEARTBEATs. Every
SET_ATTITUDE_TARGET the ground sends is decoded and checked (:func:`target_violations`) before any
fault touches it: what the ground station put on the wire.

Episodic faults are timed from :meth:`FaultProxy.start_faults` (the caller's "now the flight is in
the phase to test"); loss, duplication and reordering apply from the first datagram.

As a process: ``python -m drivers.faults.udp --upstream 127.0.0.1:PORT --spec JSON`` prints
``READY {"port": N}``, starts the episodic faults on a ``start`` line on stdin, and at stdin's end
prints ``STATS {...}`` (:meth:`FaultProxy.stats`) and exits.
"""

from __future__ import annotations

import argparse
import json
import math
import random
import select
import socket
import sys
import threading
import time
from dataclasses import asdict, dataclass, field
from typing import Any

from drivers.faults.mutate import KINDS, Mutator, target_violations
from drivers.mavlink.codec import MavCodec, mav

Addr = tuple[str, int]


@dataclass
class ProxySpec:
    loss: float = 0.0
    """probability that a datagram is lost (each direction)"""
    duplicate: float = 0.0
    """probability that a datagram is sent twice"""
    reorder: float = 0.0
    """probability that a datagram is held back and sent after the next one"""
    burst_every_s: float = 0.0
    """after the start: a total outage of ``burst_s`` every this many seconds (0 = none)"""
    burst_s: float = 0.2
    mutations: int = 0
    """mutated frames to inject from the start on (vehicle → ground)"""
    mutation_rate_hz: float = 2000.0
    mutation_kinds: tuple[str, ...] = KINDS
    clock_jump_at_s: float | None = None
    second_autopilot_at_s: float | None = None
    spoof_at_s: float | None = None
    tilt_max_deg: float = 25.0
    """the tilt limit the attitude targets are checked against"""
    seed: int = 0


@dataclass
class ProxyStats:
    up: int = 0
    """datagrams ground → vehicle"""
    down: int = 0
    lost: int = 0
    duplicated: int = 0
    reordered: int = 0
    burst_dropped: int = 0
    mutated: dict[str, int] = field(default_factory=dict)
    targets: int = 0
    targets_invalid: int = 0
    invalid_examples: list[str] = field(default_factory=list)
    ground_bad_bytes: int = 0
    """bytes from the ground station that are no valid MAVLink (there should be none)"""
    clock_rewritten: int = 0
    injected_heartbeats: int = 0
    t_start: float | None = None
    """time.monotonic() of start_faults()"""
    events: dict[str, float] = field(default_factory=dict)
    """fault name → time.monotonic() of its onset"""


class FaultProxy:
    def __init__(self, upstream: Addr, spec: ProxySpec, host: str = "127.0.0.1") -> None:
        self.upstream = upstream
        self.spec = spec
        self.rng = random.Random(spec.seed)
        self.mutator = Mutator(spec.seed + 1, tuple(spec.mutation_kinds))
        self._gs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._gs.bind((host, 0))
        self._veh = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._veh.bind((host, 0))
        self._side = {name: socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for name in ("spoof", "second")}
        for s in self._side.values():
            s.bind((host, 0))
        for s in (self._gs, self._veh):
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self._gs_addr: Addr | None = None
        self._held: dict[str, tuple[float, bytes]] = {}
        self._check = MavCodec(255, 0)
        self._rewriter = mav.MAVLink(None)
        self._rewriter.robust_parsing = True
        self._packer = mav.MAVLink(None)
        self._clock_offset_ms: int | None = None
        self._side_codec = {"spoof": MavCodec(1, 1), "second": MavCodec(2, 1)}
        self._next_hb = {"spoof": 0.0, "second": 0.0}
        self.stats = ProxyStats()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="fault-proxy", daemon=True)

    @property
    def port(self) -> int:
        return int(self._gs.getsockname()[1])

    @property
    def url(self) -> str:
        return f"udpout:127.0.0.1:{self.port}"

    def start(self) -> FaultProxy:
        self._thread.start()
        return self

    def start_faults(self) -> None:
        with self._lock:
            if self.stats.t_start is None:
                self.stats.t_start = time.monotonic()

    def stop(self) -> ProxyStats:
        self._stop.set()
        self._thread.join(2.0)
        for s in (self._gs, self._veh, *self._side.values()):
            s.close()
        return self.stats

    # --- timing -------------------------------------------------------------------------------

    def _since_start(self, now: float) -> float | None:
        t0 = self.stats.t_start
        return None if t0 is None else now - t0

    def _active(self, name: str, at_s: float | None, now: float) -> bool:
        t = self._since_start(now)
        if at_s is None or t is None or t < at_s:
            return False
        self.stats.events.setdefault(name, now)
        return True

    def _in_burst(self, now: float) -> bool:
        sp, t = self.spec, self._since_start(now)
        if sp.burst_every_s <= 0.0 or t is None:
            return False
        k = math.floor(t / sp.burst_every_s)
        if k < 1 or t - k * sp.burst_every_s >= sp.burst_s:
            return False
        self.stats.events.setdefault("burst", now)
        return True

    # --- the loop -----------------------------------------------------------------------------

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select([self._gs, self._veh], [], [], 0.005)
            except (OSError, ValueError):
                return
            now = time.monotonic()
            with self._lock:
                for sock in ready:
                    for data, addr in self._drain(sock):
                        if sock is self._gs:
                            self._from_ground(data, addr, now)
                        else:
                            self._from_vehicle(data, now)
                self._periodic(now)

    @staticmethod
    def _drain(sock: socket.socket) -> list[tuple[bytes, Addr]]:
        out = []
        for _ in range(256):
            try:
                data, addr = sock.recvfrom(65535, socket.MSG_DONTWAIT)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break
            out.append((data, addr))
        return out

    def _from_ground(self, data: bytes, addr: Addr, now: float) -> None:
        self._gs_addr = addr
        self.stats.up += 1
        bad = self._check.bad_bytes
        for m in self._check.decode(data):
            if m.get_type() == "SET_ATTITUDE_TARGET":
                self.stats.targets += 1
                v = target_violations(m, math.radians(self.spec.tilt_max_deg))
                if v:
                    self.stats.targets_invalid += 1
                    if len(self.stats.invalid_examples) < 5:
                        self.stats.invalid_examples.append(f"{v}: q={list(m.q)} thrust={m.thrust}")
        self.stats.ground_bad_bytes += self._check.bad_bytes - bad
        self._impair("up", data, now)

    def _from_vehicle(self, data: bytes, now: float) -> None:
        self.stats.down += 1
        if self._gs_addr is None:
            return
        if self._active("clock_jump", self.spec.clock_jump_at_s, now):
            data = self._jump_clock(data)
        self._impair("down", data, now)
        self._inject_mutations(data, now)

    def _send(self, direction: str, data: bytes) -> None:
        try:
            if direction == "up":
                self._veh.sendto(data, self.upstream)
            elif self._gs_addr is not None:
                self._gs.sendto(data, self._gs_addr)
        except OSError:
            pass

    def _impair(self, direction: str, data: bytes, now: float) -> None:
        st, sp, rng = self.stats, self.spec, self.rng
        if sp.loss or sp.duplicate or sp.reorder:
            st.events.setdefault("impairment", now)  # from the first datagram on
        if self._in_burst(now):
            st.burst_dropped += 1
            return
        if sp.loss > 0.0 and rng.random() < sp.loss:
            st.lost += 1
            return
        copies = 2 if sp.duplicate > 0.0 and rng.random() < sp.duplicate else 1
        st.duplicated += copies - 1
        if sp.reorder > 0.0 and direction not in self._held and rng.random() < sp.reorder:
            self._held[direction] = (now, data)
            st.reordered += 1
            return
        for _ in range(copies):
            self._send(direction, data)
        held = self._held.pop(direction, None)
        if held is not None:
            self._send(direction, held[1])

    def _periodic(self, now: float) -> None:
        for direction, (t, data) in list(self._held.items()):
            if now - t > 0.05:  # nothing came after it: let it go, late
                del self._held[direction]
                self._send(direction, data)
        if self._gs_addr is None:
            return
        for name, at in (("spoof", self.spec.spoof_at_s), ("second", self.spec.second_autopilot_at_s)):
            if self._active(name, at, now) and now >= self._next_hb[name]:
                self._next_hb[name] = now + 1.0
                hb = self._side_codec[name].encode(
                    "heartbeat", mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_ARDUPILOTMEGA,
                    mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 0, mav.MAV_STATE_STANDBY)
                try:
                    self._side[name].sendto(hb, self._gs_addr)
                except OSError:
                    pass
                self.stats.injected_heartbeats += 1

    # --- mutations and the clock jump ---------------------------------------------------------

    def _inject_mutations(self, data: bytes, now: float) -> None:
        sp, t = self.spec, self._since_start(now)
        if sp.mutations <= 0 or t is None:
            return
        done = sum(self.stats.mutated.values())
        due = min(sp.mutations, int(t * sp.mutation_rate_hz) + 1)
        if done < due:
            self.stats.events.setdefault("mutations", now)
        for _ in range(max(0, due - done)):
            out = None
            for _attempt in range(5):
                out = self.mutator.mutate(data)
                if out is not None:
                    break
            if out is None:
                out = self.mutator.mutate(data, "bitflip")
            if out is None:
                return
            kind, frame = out
            self.stats.mutated[kind] = self.stats.mutated.get(kind, 0) + 1
            self._send("down", frame)

    def _jump_clock(self, data: bytes) -> bytes:
        try:
            msgs = self._rewriter.parse_buffer(data) or []
        except Exception:  # noqa: BLE001
            return data
        out = bytearray()
        for m in msgs:
            if m.get_type() in ("BAD_DATA", "UNKNOWN"):
                return data
            self._shift(m)
            p = self._packer
            p.srcSystem, p.srcComponent, p.seq = m.get_srcSystem(), m.get_srcComponent(), m.get_seq()
            try:
                out += m.pack(p)
            except Exception:  # noqa: BLE001
                return data
        self.stats.clock_rewritten += 1
        return bytes(out) if out else data

    def _shift(self, m: Any) -> None:
        names = m.fieldnames
        if self._clock_offset_ms is None:
            if "time_boot_ms" not in names:
                return
            self._clock_offset_ms = max(0, int(m.time_boot_ms) - 100)  # vehicle time restarts at 0.1 s
        off = self._clock_offset_ms
        if "time_boot_ms" in names:
            m.time_boot_ms = max(0, int(m.time_boot_ms) - off)
        if "time_usec" in names and 0 < m.time_usec < 10**15:  # since boot, not Unix time
            m.time_usec = max(0, int(m.time_usec) - off * 1000)
        if m.get_type() == "TIMESYNC":
            if m.tc1 != 0:
                m.tc1 = max(0, int(m.tc1) - off * 1_000_000)
            else:
                m.ts1 = max(0, int(m.ts1) - off * 1_000_000)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m drivers.faults.udp", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--upstream", required=True, help="the vehicle's HOST:PORT")
    p.add_argument("--spec", default="{}", help="ProxySpec fields as JSON")
    args = p.parse_args(argv)
    host, _, port = args.upstream.rpartition(":")
    spec = ProxySpec(**json.loads(args.spec))
    proxy = FaultProxy((host, int(port)), spec).start()
    print("READY " + json.dumps({"port": proxy.port}), flush=True)
    for line in sys.stdin:
        if line.strip() == "start":
            proxy.start_faults()
    print("STATS " + json.dumps(asdict(proxy.stop())), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
