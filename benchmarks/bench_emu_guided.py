"""The emulator's GUIDED_NOGPS braking against the SITL contract (shared/MAVLINK.md): how long after
GUID_OPTIONS is cleared in flight thrust 0.5 holds (|climb| < 0.3 m/s; the contract allows 4 s), and
how far the climb rate overshoots through zero after a GUID_TIMEOUT (the contract: hold, no sinking).

Run: .venv/bin/python benchmarks/bench_emu_guided.py
Lockstep over MAVLink (tests/sim/mavclient.py), so the figures are the same on any machine.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from drivers.mavlink.codec import mav  # noqa: E402
from tests.sim.mavclient import LEVEL, GcsClient, arm_guided_nogps  # noqa: E402

HOLD_MPS = 0.3


def _trace(c: GcsClient, seconds: float, thrust: float | None) -> list[float]:
    out = []
    each = None if thrust is None else (lambda: c.target(LEVEL, thrust))
    for _ in range(round(seconds / 0.05)):
        c.run(0.05, step=0.05, each=each)
        out.append(c.vz_up())
    return out


def _settle_s(trace: list[float]) -> float | None:
    """The time after which |climb| stays under HOLD_MPS (None: never)."""
    for i in range(len(trace)):
        if all(abs(v) < HOLD_MPS for v in trace[i:]):
            return 0.05 * (i + 1)
    return None


def clear_in_flight(phases: list[tuple[float, float]]) -> tuple[float, float | None]:
    c = GcsClient()
    arm_guided_nogps(c)
    for thr, dur in phases:
        c.run(dur, step=0.05, each=lambda thr=thr: c.target(LEVEL, thr))
    vz0 = c.vz_up()
    c.set_param("GUID_OPTIONS", 0.0, mav.MAV_PARAM_TYPE_INT32)
    return vz0, _settle_s(_trace(c, 8.0, 0.5))


def timeout_brake(phases: list[tuple[float, float]]) -> tuple[float, float, float | None]:
    """``phases``: (thrust in units of the true hover thrust, seconds), then no targets."""
    c = GcsClient(["sim.autopilot.guid_timeout_s=1.0"])
    arm_guided_nogps(c)
    hover = c.world.hover_throttle
    for f, dur in phases:
        c.run(dur, step=0.05, each=lambda f=f: c.target(LEVEL, hover * f))
    c.run(1.0)  # GUID_TIMEOUT
    vz0 = c.vz_up()
    trace = _trace(c, 5.0, None)
    sign = 1.0 if vz0 > 0 else -1.0
    return vz0, -min(sign * v for v in trace), _settle_s(trace)


def main() -> None:
    print(f"GUID_OPTIONS cleared in flight, then thrust 0.5 at 20 Hz: time to |climb| < {HOLD_MPS}")
    for name, phases in (("thrust 0.5 for 6 s", [(0.5, 6.0)]),
                         ("thrust 0.5 for 3 s", [(0.5, 3.0)]),
                         ("0.5 for 3 s, 0.15 for 3 s", [(0.5, 3.0), (0.15, 3.0)]),
                         ("0.42 for 2 s", [(0.42, 2.0)])):
        vz0, t = clear_in_flight(phases)
        print(f"  {name:30s} climb {vz0:+6.2f} m/s -> {'never' if t is None else f'{t:.2f} s'}")
    print("GUID_TIMEOUT (1 s) after thrust targets: overshoot through zero, time to hold after it")
    for name, phases in (("hover x 1.06 for 4 s", [(1.06, 4.0)]),
                         ("hover x 1.25 for 1.5 s", [(1.25, 1.5)]),
                         ("x 1.39 for 3 s, x 0.5 for 2 s", [(0.5 / 0.36, 3.0), (0.5, 2.0)])):
        vz0, over, t = timeout_brake(phases)
        print(f"  {name:30s} climb {vz0:+6.2f} m/s -> overshoot {max(over, 0.0):.2f} m/s, "
              f"hold after {'never' if t is None else f'{t:.2f} s'}")


if __name__ == "__main__":
    main()
