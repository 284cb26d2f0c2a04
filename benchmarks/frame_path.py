"""Which of our modules one video frame passes through, from the frame to the attitude target.

    .venv/bin/python benchmarks/frame_path.py

Flies paper-experiment in lockstep until the vehicle is terrain following, then traces one loop
iteration that processes a frame and sends a command (``sys.setprofile``): it prints the modules of
``groundstation``, ``drivers`` and ``web`` in the order they are first entered (the simulated vehicle
stepping alongside left out), how many times the path enters each (every call into it from another
module counts), the totals and how often the terrain estimate is computed.
"""

from __future__ import annotations

import sys
from collections import Counter

OURS = ("groundstation", "drivers", "web")
#: the simulated vehicle and its lockstep clock stepping alongside: not the ground station's path
NOT_THE_PATH = ("drivers.sim.", "groundstation.app.clock", "groundstation.flight.clock",
                "groundstation.app.simvehicle", "groundstation.cli.simvehicle")


def _ours(mod: str) -> bool:
    return mod.split(".")[0] in OURS and (mod == "drivers.sim.video_inprocess"
                                          or not mod.startswith(NOT_THE_PATH))


def _start():
    try:  # the layout since issue 11
        from groundstation.cli.session import start_sim_flight
    except ImportError:  # before it
        from groundstation.app.session import start_sim_flight  # type: ignore[no-redef]
    from groundstation.config import load_scenario

    cfg = load_scenario("paper-experiment", ["camera.width_px=160", "camera.height_px=120",
                                             "flight.settle_s=1", "flight.follow_time_s=20"])
    return start_sim_flight(cfg, lockstep=True)


def main() -> None:
    run, sim = _start()
    app = run.app
    period = 1.0 / run.cfg.flight.command_rate_min_hz
    last = -1
    try:
        for _ in range(2000):
            frame = app.video.wait(last, period)
            if frame is not None and app.fsm.state.value == "FOLLOWING" and frame.seq > last:
                break
            if frame is not None:
                last = frame.seq
            app.tick(frame)
            run._plan_step()
        else:
            raise SystemExit("never reached FOLLOWING")
        order: list[str] = []
        entries: Counter[str] = Counter()
        estimates = [0]
        stack: list[str] = []

        def prof(frame_, event, arg):  # noqa: ANN001
            if event not in ("call", "return"):
                return
            mod = frame_.f_globals.get("__name__", "")
            if event == "call":
                if frame_.f_code.co_name == "estimate" and mod.endswith("core.estimator"):
                    estimates[0] += 1
                ours = _ours(mod)
                if ours and (not stack or stack[-1] != mod):
                    entries[mod] += 1
                    if mod not in order:
                        order.append(mod)
                stack.append(mod if ours else (stack[-1] if stack else ""))
            elif stack:
                stack.pop()

        sys.setprofile(prof)
        try:
            app.tick(frame)
        finally:
            sys.setprofile(None)
        for m in order:
            print(f"{entries[m]:4d}  {m}")
        print(f"{len(order)} modules, {sum(entries.values())} entries; "
              f"the terrain estimate computed {estimates[0]} times")
    finally:
        run.app.stop()
        sim.stop()


if __name__ == "__main__":
    main()
