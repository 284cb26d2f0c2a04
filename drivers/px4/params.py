"""The PX4 driver's parameters (``link.params``): MAVSDK's param plugin, float or int by what PX4
answers, and the pre-flight check of the offboard path. Owns which parameters are integers."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

from groundstation.config.link import LinkConfig
from groundstation.ports import AttitudeControlSetup, CommandRejected

if TYPE_CHECKING:
    from mavsdk.plugins.param.param import Param


class Px4Params:
    """``get`` / ``set`` (read back after writing) and ``prepare_attitude_control``;
    ``ensure_alive`` raises ``LinkLost`` when the autopilot stopped answering."""

    def __init__(self, param: Param, cfg: LinkConfig, *, ensure_alive: Callable[[], None]):
        self._param = param
        self._cfg = cfg
        self._ensure_alive = ensure_alive
        self._int_params: set[str] = set()

    def get(self, name: str, timeout_s: float = 3.0) -> float:
        self._ensure_alive()
        from mavsdk.plugins.param.param import ParamError

        try:
            if name not in self._int_params:
                return float(self._param.get_param_float(name))
        except ParamError as exc:
            if "WRONG_TYPE" not in repr(exc.result):
                raise CommandRejected(f"{name}: {exc.result!r}") from None
        try:
            v = float(self._param.get_param_int(name))
        except ParamError as exc:
            raise CommandRejected(f"{name}: {exc.result!r}") from None
        self._int_params.add(name)
        return v

    def set(self, name: str, value: float, timeout_s: float = 3.0) -> float:
        self._ensure_alive()
        from mavsdk.plugins.param.param import ParamError

        if not math.isfinite(value):
            raise CommandRejected(f"{name}: refusing to send a non-finite value {value!r}")
        self.get(name, timeout_s)
        try:
            if name in self._int_params:
                self._param.set_param_int(name, int(round(value)))
            else:
                self._param.set_param_float(name, float(value))
        except ParamError as exc:
            raise CommandRejected(f"{name} = {value}: {exc.result!r}") from None
        return self.get(name, timeout_s)

    def prepare_attitude_control(self, timeout_s: float = 10.0) -> AttitudeControlSetup:
        cfg = self._cfg
        vals = {n: self.get(n, timeout_s) for n in
                ("MPC_THR_HOVER", "COM_OF_LOSS_T", "COM_OBL_RC_ACT", "NAV_DLL_ACT")}
        loss = vals["COM_OF_LOSS_T"]
        ok = cfg.guid_timeout_lo_s <= loss <= cfg.guid_timeout_hi_s
        warnings = [] if ok else [f"COM_OF_LOSS_T = {loss:g} s outside [{cfg.guid_timeout_lo_s:g}, "
                                  f"{cfg.guid_timeout_hi_s:g}] s"]
        if vals["NAV_DLL_ACT"] == 0:
            warnings.append("NAV_DLL_ACT = 0: no data-link-loss failsafe on the vehicle")
        return AttitudeControlSetup(True, vals["MPC_THR_HOVER"], loss, ok, False, False,
                                    int(vals["NAV_DLL_ACT"]), 0, vals, tuple(warnings))
