"""The ArduPilot driver's parameters (``link.params``): PARAM_REQUEST_READ / PARAM_SET confirmed by
PARAM_VALUE, and the pre-flight set-up of the attitude-target path.

Owns the PARAM_VALUE cache (registered with the session) and what it says about ATC_ANGLE_BOOST,
which the link's target path reads through :attr:`ArduPilotParams.angle_boost`.
"""

from __future__ import annotations

import math
from functools import partial

import numpy as np

from drivers.mavlink.codec import MAVLinkMessage, text_of
from drivers.mavlink.session import MavlinkSession
from groundstation.config.link import LinkConfig
from groundstation.ports import AttitudeControlSetup, Clock, CommandRejected

GUID_OPTIONS_THRUST = 8
"""GUID_OPTIONS bit 3: SET_ATTITUDE_TARGET's thrust is thrust (not a climb rate)"""


class ArduPilotParams:
    """``get`` / ``set`` with confirmation, and ``prepare_attitude_control``."""

    def __init__(self, session: MavlinkSession, clock: Clock, cfg: LinkConfig):
        self._s = session
        self._clock = clock
        self._cfg = cfg
        self._values: dict[str, tuple[float, int, int]] = {}
        """name → (value, MAV_PARAM_TYPE, arrival number); the number orders replies after
        requests"""
        self._seq = 0
        self._angle_boost = True  # ArduPilot's default until a PARAM_VALUE says otherwise
        session.register("PARAM_VALUE", self._on_value)

    @property
    def angle_boost(self) -> bool:
        """ATC_ANGLE_BOOST is on (as last reported; on until the vehicle says otherwise)."""
        return self._angle_boost

    def _on_value(self, m: MAVLinkMessage, t: float) -> None:
        name = text_of(m.param_id)
        value = float(m.param_value)
        if not math.isfinite(value):
            self._s.counters["nonfinite"] += 1
            return
        self._seq += 1
        self._values[name] = (value, int(m.param_type), self._seq)
        if name == "ATC_ANGLE_BOOST":
            self._angle_boost = value != 0.0

    def _newer(self, name: str, seq: int) -> bool:
        """A PARAM_VALUE for ``name`` arrived after arrival number ``seq`` (session lock held)."""
        v = self._values.get(name)
        return v is not None and v[2] > seq

    # --- parameters ---------------------------------------------------------------------------

    def request(self, name: str) -> None:
        """PARAM_REQUEST_READ, fire and forget (the reply lands in the cache)."""
        s = self._s
        s.encode_send("param_request_read", s.target_system or 0, s.target_component,
                      name.encode(), -1)

    def get(self, name: str, timeout_s: float = 3.0) -> float:
        s = self._s
        s.ensure_alive()
        deadline = self._clock.now() + timeout_s
        while True:
            t_req = self._clock.now()
            with s.lock:
                seq = self._seq
            self.request(name)
            wait = min(self._cfg.param_timeout_s, deadline - t_req)
            if s.wait_until(partial(self._newer, name, seq), wait):
                return self._values[name][0]
            if self._clock.now() >= deadline:
                s.ensure_alive()
                raise CommandRejected(f"no PARAM_VALUE for {name} within {timeout_s:.1f} s "
                                      "(unknown parameter?)")

    def _confirmed(self, name: str, seq: int, value: float) -> bool:
        """A PARAM_VALUE for ``name`` with ``value`` (as float32) arrived after arrival ``seq``."""
        v = self._values.get(name)
        return v is not None and v[2] > seq and math.isclose(v[0], value, rel_tol=1e-6, abs_tol=1e-6)

    def set(self, name: str, value: float, timeout_s: float = 3.0) -> float:
        """PARAM_SET until the vehicle answers with ``value`` (resent every ``param_timeout_s``);
        a late or duplicated answer to an earlier request, with the old value, does not confirm
        it. At ``timeout_s`` the vehicle's latest other answer is returned (it refused the value),
        or :class:`CommandRejected` when it gave none."""
        s = self._s
        if not math.isfinite(value):
            raise CommandRejected(f"{name}: refusing to send a non-finite value {value!r}")
        if name not in self._values:
            self.get(name, timeout_s)
        ptype = self._values[name][1]
        want = float(np.float32(value))
        deadline = self._clock.now() + timeout_s
        with s.lock:
            first = self._seq
        while True:
            t_req = self._clock.now()
            with s.lock:
                seq = self._seq
            s.encode_send("param_set", s.target_system or 0, s.target_component, name.encode(),
                          float(value), ptype)
            wait = min(self._cfg.param_timeout_s, deadline - t_req)
            if s.wait_until(partial(self._confirmed, name, seq, want), wait):
                return self._values[name][0]
            if self._clock.now() >= deadline:
                s.ensure_alive()
                with s.lock:
                    if self._newer(name, first):
                        return self._values[name][0]
                raise CommandRejected(f"{name} = {value}: not confirmed within {timeout_s:.1f} s")

    def prepare_attitude_control(self, timeout_s: float = 10.0) -> AttitudeControlSetup:
        cfg = self._cfg
        confirmed: dict[str, float] = {}
        warnings: list[str] = []

        def read(name: str) -> float:
            confirmed[name] = self.get(name, timeout_s)
            return confirmed[name]

        opts = int(read("GUID_OPTIONS"))
        if cfg.thrust_as_thrust and not opts & GUID_OPTIONS_THRUST:
            opts = int(self.set("GUID_OPTIONS", float(opts | GUID_OPTIONS_THRUST), timeout_s))
            confirmed["GUID_OPTIONS"] = float(opts)
        thrust = bool(opts & GUID_OPTIONS_THRUST)
        if not thrust:
            warnings.append("GUID_OPTIONS bit 3 clear: the thrust of a target is a climb rate")
        boost = read("ATC_ANGLE_BOOST") != 0.0
        if boost and cfg.disable_angle_boost:
            boost = self.set("ATC_ANGLE_BOOST", 0.0, timeout_s) != 0.0
            confirmed["ATC_ANGLE_BOOST"] = 1.0 if boost else 0.0
        if boost:
            warnings.append("ATC_ANGLE_BOOST = 1: the driver divides the 1/cos(tilt) boost out")
        with self._s.lock:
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
