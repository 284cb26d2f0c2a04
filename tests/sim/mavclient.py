"""A bare pymavlink ground station for the emulator tests: the real World, the real emulator, the
runner in lockstep, MAVLink 2 bytes over an in-memory pipe (deterministic, no sleeping)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from drivers.mavlink.codec import MavCodec, mav
from drivers.sim.autopilot import make_emulator
from drivers.sim.runner import SimRunner
from drivers.sim.world import World
from drivers.transport import pipe_pair
from groundstation.config import build_config

Msg = Any


class GcsClient:
    def __init__(self, overrides: Sequence[str] = (), data: dict[str, Any] | None = None,
                 sysid: int = 255, heartbeat: bool = True):
        # frames are not needed here: capture at the minimum rate (rendering dominates the cost)
        self.cfg = build_config(data or {}, ["sim.camera.rate_hz=1", *overrides])
        self.world = World(self.cfg)
        self.gs, self.ve = pipe_pair()
        self.emu = make_emulator(self.world, self.cfg, self.ve)
        self.runner = SimRunner(self.world, self.emu)
        self.codec = MavCodec(sysid, 190)
        self.heartbeat = heartbeat
        self.log: list[tuple[float, Msg]] = []
        self._next_hb = 0.0

    @property
    def t(self) -> float:
        return float(self.world.t_s)

    @property
    def vehicle_t(self) -> float:
        return float(self.emu.time_boot_s)

    def send(self, name: str, *args: Any) -> None:
        self.gs.write(self.codec.encode(name, *args))

    def command(self, cmd: int, *params: float, target: int = 1) -> None:
        p = (list(params) + [0.0] * 7)[:7]
        self.send("command_long", target, 1, cmd, 0, *p)

    def run(self, dt: float, step: float = 0.01,
            each: Callable[[], None] | None = None) -> list[Msg]:
        """Advance ``dt`` of simulated time; every message received meanwhile."""
        out: list[Msg] = []
        end = self.t + dt
        while self.t < end - 1e-9:
            if self.heartbeat and self.t >= self._next_hb:
                self._next_hb = self.t + 1.0
                self.send("heartbeat", mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0,
                          mav.MAV_STATE_ACTIVE)
            if each is not None:
                each()
            self.runner.advance_to(min(self.t + step, end))
            for m in self.codec.decode(self.gs.read()):
                self.log.append((self.t, m))
                out.append(m)
        return out

    def ack(self, cmd: int, *params: float, timeout: float = 1.0) -> int | None:
        """Send a COMMAND_LONG, return its COMMAND_ACK result (None = none)."""
        self.command(cmd, *params)
        for m in self.run_until(lambda m: m.get_type() == "COMMAND_ACK" and m.command == cmd,
                                timeout):
            if m.get_type() == "COMMAND_ACK" and m.command == cmd:
                return int(m.result)
        return None

    def run_until(self, pred: Callable[[Msg], bool], timeout: float) -> list[Msg]:
        out: list[Msg] = []
        end = self.t + timeout
        while self.t < end:
            got = self.run(0.01)
            out += got
            if any(pred(m) for m in got):
                break
        return out

    def texts(self, since: float = 0.0) -> list[str]:
        """STATUSTEXT since ``since``, MAVLink 2 chunks (same non-zero id) joined."""
        out: list[str] = []
        chunks: dict[int, list[str]] = {}
        for t, m in self.log:
            if m.get_type() != "STATUSTEXT" or t < since:
                continue
            if m.id:
                chunks.setdefault(m.id, []).append(m.text)
                if len(m.text) < 50:
                    out.append("".join(chunks.pop(m.id)))
            else:
                out.append(m.text)
        return out

    def last(self, kind: str) -> Msg | None:
        for _, m in reversed(self.log):
            if m.get_type() == kind:
                return m
        return None

    def param(self, name: str, timeout: float = 1.0) -> Msg | None:
        self.send("param_request_read", 1, 1, name.encode(), -1)
        for m in self.run_until(lambda m: m.get_type() == "PARAM_VALUE", timeout):
            if m.get_type() == "PARAM_VALUE" and m.param_id == name:
                return m
        return None

    def set_param(self, name: str, value: float, ptype: int = mav.MAV_PARAM_TYPE_REAL32,
                  timeout: float = 1.0) -> Msg | None:
        self.send("param_set", 1, 1, name.encode(), float(value), ptype)
        for m in self.run_until(lambda m: m.get_type() == "PARAM_VALUE", timeout):
            if m.get_type() == "PARAM_VALUE" and m.param_id == name:
                return m
        return None

    def target(self, q: Sequence[float], thrust: float, type_mask: int = 0b111) -> None:
        self.send("set_attitude_target", int(self.vehicle_t * 1000), 1, 1, type_mask,
                  [float(x) for x in q], 0.0, 0.0, 0.0, float(thrust))

    def height(self) -> float:
        return -float(self.world.truth.p_ned[2])

    def vz_up(self) -> float:
        return -float(self.world.truth.v_ned[2])


LEVEL = (1.0, 0.0, 0.0, 0.0)


def arm_guided_nogps(c: GcsClient, thrust_mode: bool = True) -> None:
    """Wait for the estimator, GUIDED_NOGPS, GUID_OPTIONS bit 3 (optionally), arm, spool up."""
    if not c.emu.estimator_ready:
        c.run(c.cfg.sim.autopilot.estimator_ready_s - c.vehicle_t + 0.05)
    assert c.ack(mav.MAV_CMD_DO_SET_MODE, 1, 20) == mav.MAV_RESULT_ACCEPTED
    c.set_param("GUID_OPTIONS", 8.0 if thrust_mode else 0.0, mav.MAV_PARAM_TYPE_INT32)
    assert c.ack(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED
    c.run(c.cfg.sim.autopilot.spool_up_s + 0.05, each=lambda: c.target(LEVEL, 0.05 if thrust_mode
                                                                      else 0.5))


def climb_to(c: GcsClient, h_m: float, settle_s: float = 4.0) -> None:
    """Thrust-mode targets from a PD on the TRUE height until settled at ``h_m``."""
    hover = c.world.hover_throttle

    def step() -> None:
        e = h_m - c.height()
        thr = hover * (1.0 + min(max(0.8 * e - 1.2 * c.vz_up(), -0.5), 0.5))
        c.target(LEVEL, thr)

    end = c.t + 30.0
    while c.t < end and abs(c.height() - h_m) > 0.3:
        c.run(0.05, step=0.05, each=step)
    c.run(settle_s, step=0.05, each=step)
