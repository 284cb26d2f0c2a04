"""The ArduPilot driver's parameter protocol and the pre-flight set-up of the attitude-target path.

A mixin of :class:`drivers.mavlink.ardupilot.ArduPilotLink` (its session, clock, configuration and
the PARAM_VALUE cache filled by its reader), kept apart so that each module stays one concept.
"""

from __future__ import annotations

import math
from typing import Any

from groundstation.ports import AttitudeControlSetup, CommandRejected

GUID_OPTIONS_THRUST = 8
"""GUID_OPTIONS bit 3: SET_ATTITUDE_TARGET's thrust is thrust (not a climb rate)"""


class ArduPilotParams:
    """PARAM_REQUEST_READ / PARAM_SET with confirmation, and ``prepare_attitude_control``."""

    # state provided by ArduPilotLink
    cfg: Any
    clock: Any
    session: Any
    _params: dict[str, tuple[float, int, int]]
    _param_seq: int
    _angle_boost: bool

    def _alive(self) -> None: ...

    # --- parameters ---------------------------------------------------------------------------

    def _request_param(self, name: str) -> None:
        s = self.session
        s.encode_send("param_request_read", s.target_system or 0, s.target_component,
                      name.encode(), -1)

    def get_param(self, name: str, timeout_s: float = 3.0) -> float:
        s = self.session
        self._alive()
        deadline = self.clock.now() + timeout_s
        while True:
            t_req = self.clock.now()
            with s.lock:
                seq = self._param_seq
            self._request_param(name)
            wait = min(self.cfg.param_timeout_s, deadline - t_req)
            if s.wait_until(lambda seq=seq: name in self._params and self._params[name][2] > seq,
                            wait):
                return self._params[name][0]
            if self.clock.now() >= deadline:
                self._alive()
                raise CommandRejected(f"no PARAM_VALUE for {name} within {timeout_s:.1f} s "
                                      "(unknown parameter?)")

    def set_param(self, name: str, value: float, timeout_s: float = 3.0) -> float:
        s = self.session
        if not math.isfinite(value):
            raise CommandRejected(f"{name}: refusing to send a non-finite value {value!r}")
        if name not in self._params:
            self.get_param(name, timeout_s)
        ptype = self._params[name][1]
        deadline = self.clock.now() + timeout_s
        while True:
            t_req = self.clock.now()
            with s.lock:
                seq = self._param_seq
            s.encode_send("param_set", s.target_system or 0, s.target_component, name.encode(),
                          float(value), ptype)
            wait = min(self.cfg.param_timeout_s, deadline - t_req)
            if s.wait_until(lambda seq=seq: self._params[name][2] > seq, wait):
                return self._params[name][0]
            if self.clock.now() >= deadline:
                self._alive()
                raise CommandRejected(f"{name} = {value}: not confirmed within {timeout_s:.1f} s")

    def prepare_attitude_control(self, timeout_s: float = 10.0) -> AttitudeControlSetup:
        cfg = self.cfg
        confirmed: dict[str, float] = {}
        warnings: list[str] = []

        def read(name: str) -> float:
            confirmed[name] = self.get_param(name, timeout_s)
            return confirmed[name]

        opts = int(read("GUID_OPTIONS"))
        if cfg.thrust_as_thrust and not opts & GUID_OPTIONS_THRUST:
            opts = int(self.set_param("GUID_OPTIONS", float(opts | GUID_OPTIONS_THRUST), timeout_s))
            confirmed["GUID_OPTIONS"] = float(opts)
        thrust = bool(opts & GUID_OPTIONS_THRUST)
        if not thrust:
            warnings.append("GUID_OPTIONS bit 3 clear: the thrust of a target is a climb rate")
        boost = read("ATC_ANGLE_BOOST") != 0.0
        if boost and cfg.disable_angle_boost:
            boost = self.set_param("ATC_ANGLE_BOOST", 0.0, timeout_s) != 0.0
            confirmed["ATC_ANGLE_BOOST"] = 1.0 if boost else 0.0
        if boost:
            warnings.append("ATC_ANGLE_BOOST = 1: the driver divides the 1/cos(tilt) boost out")
        with self.session.lock:
            self._angle_boost = boost
        hover = read("MOT_THST_HOVER")
        timeout = read("GUID_TIMEOUT")
        ok = cfg.guid_timeout_lo_s <= timeout <= cfg.guid_timeout_hi_s
        if not ok:
            warnings.append(f"GUID_TIMEOUT = {timeout:g} s outside [{cfg.guid_timeout_lo_s:g}, "
                            f"{cfg.guid_timeout_hi_s:g}] s")
        fs = int(read("FS_GCS_ENABLE"))
        if fs == 0:
            warnings.append("FS_GCS_ENABLE = 0: no GCS failsafe on the vehicle")
        for extra in ("ANGLE_MAX", "DISARM_DELAY"):
            try:
                read(extra)
            except CommandRejected:
                pass
        return AttitudeControlSetup(thrust, hover, timeout, ok, boost, boost, fs, opts, confirmed,
                                    tuple(warnings))
