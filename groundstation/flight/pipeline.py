"""The deterministic processing chain of one flight: samples and frames in, one command out.

Used by the live flight loop and by replay, so that a recorded run is reproduced exactly: for the
same sequence of ``on_sample`` / ``on_frame`` / ``estimate`` / ``command`` calls it computes the same
values. Three parts, each owning its state, in the order a frame goes through them:

- :class:`~groundstation.flight.telemetry.Telemetry`: samples → latest vehicle state, filtered
  velocity, accelerometer bias, height and distance;
- :class:`~groundstation.flight.vision.VisionChain`: frames → capture time → flow front-end →
  terrain estimator (applied at capture time); :meth:`Pipeline.estimate` predicts it to the command
  time, once per loop iteration;
- :class:`~groundstation.flight.command.Commander`: that estimate → law (11) (or the level hold,
  climb, ramp) → limits → one :class:`~groundstation.core.types.AttitudeCommand`.
"""

from __future__ import annotations

from groundstation.config import Config
from groundstation.core.contact import (
    NO_CONTACT,
    ContactInputs,
    ContactParams,
    ContactState,
    ContactVerdict,
    commanded_accel_ned,
    update_contact,
)
from groundstation.core.estimator import TerrainEstimate
from groundstation.core.frames import quat_to_rot, yaw_of
from groundstation.core.plausibility import PositionTrack, SensorBounds, check_sample
from groundstation.core.theory import lyapunov
from groundstation.core.types import (
    AttitudeCommand,
    AttitudeSample,
    BatterySample,
    ImuSample,
    LandedStateSample,
    PositionSample,
    VehicleStatus,
    VelocitySample,
)
from groundstation.flight.command import Commander, CommandInputs
from groundstation.flight.records import FlowResult, Setpoints
from groundstation.flight.telemetry import Telemetry
from groundstation.flight.types import CommandMode
from groundstation.flight.vision import VisionChain
from groundstation.ports import LinkSample, TruthSample, VideoFrame

LANDED_MAX_AGE_S = 2.0
"""an older land-detector report is not a cue"""
COMMAND_MAX_AGE_S = 0.5
"""the commanded acceleration is compared only while the last target is this recent"""


class Pipeline:
    def __init__(self, cfg: Config) -> None:
        self.cfg = cfg
        self.telemetry = Telemetry(cfg)
        self.vision = VisionChain(cfg)
        self.commander = Commander(cfg)
        self.bounds = SensorBounds()
        self.implausible_dropped = 0
        """samples beyond the physical bounds that reached the pipeline (the drivers drop them
        already; replay or another source may not)"""
        self._positions = PositionTrack()
        self.contact_params = ContactParams()
        self.contact_verdict = NO_CONTACT
        """the newest :meth:`contact` verdict (a suspicion freezes the integrators)"""
        self._contact = ContactState()
        self._last_cmd: AttitudeCommand | None = None

    # --- inputs ---------------------------------------------------------------------------------

    def on_sample(self, s: LinkSample) -> None:
        tel = self.telemetry
        if isinstance(s, AttitudeSample | ImuSample | VelocitySample | PositionSample | BatterySample):
            why, self._positions = check_sample(s, self.bounds, self._positions)
            if why is not None:
                self.implausible_dropped += 1
                return
        if isinstance(s, AttitudeSample):
            self.vision.add_attitude(s)
            tel.on_attitude(s)
            if self.commander.yaw_hold_rad is None:
                self.capture_yaw()
        elif isinstance(s, ImuSample):
            s = tel.on_imu(s)  # the estimator and the hover estimate get it without its bias
            self.vision.add_imu(s)
            self.commander.on_imu(s, tel.tilt_rad)
        elif isinstance(s, VelocitySample):
            self.vision.add_velocity(s)
            tel.on_velocity(s)
        elif isinstance(s, PositionSample):
            self.vision.add_position(s)
            tel.on_position(s)
        elif isinstance(s, BatterySample):
            tel.on_battery(s)
        elif isinstance(s, VehicleStatus):
            tel.on_status(s)
        elif isinstance(s, LandedStateSample):
            tel.on_landed(s)

    def on_frame(self, frame: VideoFrame, to_estimator: bool = True) -> FlowResult:
        """``to_estimator=False``: for the latency estimate only (VisionChain.add_frame)."""
        v = self.telemetry.velocity_ned if self.velocity_fresh(frame.t_recv_s) else None
        return self.vision.add_frame(frame, self.vision.debiased(v), to_estimator)

    def velocity_fresh(self, t_s: float) -> bool:
        """A velocity sample arrived within ``failsafe.velocity_lost_s`` (a lost source's last
        value is never used as if it were current)."""
        return t_s - self.telemetry.last_velocity_recv_s <= self.cfg.failsafe.velocity_lost_s

    def capture_yaw(self) -> None:
        """Hold the current heading (at engage, and at the first attitude)."""
        if self.telemetry.attitude_q is not None:
            self.commander.yaw_hold_rad = yaw_of(quat_to_rot(self.telemetry.attitude_q))

    # --- outputs --------------------------------------------------------------------------------

    def estimate(self, t_s: float) -> TerrainEstimate | None:
        return self.vision.estimate(t_s)

    def command(
        self,
        t_s: float,
        mode: CommandMode,
        setpoints: Setpoints,
        estimate: TerrainEstimate | None,
        truth: TruthSample | None = None,
        *,
        excitation_rad: float = 0.0,
    ) -> AttitudeCommand | None:
        """The target for ``t_s`` in ``mode``; None when there is nothing to command.
        ``excitation_rad``: the latency excitation's angle (mode EXCITE)."""
        if mode is not self.commander.active_mode and self.commander.enter(mode):
            self.telemetry.distance_since_engage_m = 0.0
        self.telemetry.engaged = mode.following
        v = self.telemetry.v_filt if self.velocity_fresh(t_s) else None
        cmd = self.commander.command(
            CommandInputs(t_s, mode, estimate, self.vision.debiased(v), setpoints, truth,
                          hold_integrators=self.contact_verdict.suspected, excitation_rad=excitation_rad,
                          height_m=self.telemetry.height_above_start_m)
        )
        self._last_cmd = cmd
        return cmd

    def contact(self, t_s: float, setpoints: Setpoints) -> ContactVerdict:
        """Advance the ground-contact detector (core.contact) to ``t_s``, once per loop iteration
        before the command; a suspicion holds the law's integrators and the hover learning."""
        tel = self.telemetry
        landed = tel.landed
        state = landed.state if landed is not None and t_s - landed.t_recv_s <= LANDED_MAX_AGE_S else None
        mode = self.commander.active_mode
        cmd = self._last_cmd if mode is not CommandMode.NONE else None
        a_cmd = None
        if cmd is not None and t_s - cmd.t_s <= COMMAND_MAX_AGE_S:
            a_cmd = commanded_accel_ned(cmd, self.cfg.vehicle.mass_kg)
        demand = abs(setpoints.v_star_mps) if mode.following else 0.0
        x = ContactInputs(t_s, state, tel.velocity_ned, tel.accel_ned, a_cmd, demand)
        self._contact, verdict = update_contact(self._contact, x, self.contact_params)
        self.contact_verdict = verdict
        self.commander.hold_hover_learning = verdict.suspected
        return verdict

    def lyapunov(self, estimate: TerrainEstimate | None, sp: Setpoints) -> float | None:
        """L of eq. (15) for a valid estimate."""
        if estimate is None or not estimate.valid:
            return None
        return lyapunov(
            float(estimate.d_m), float(estimate.d_dot_mps), self.cfg.vehicle.mass_kg, sp.kp, sp.v_star_mps,
            sp.d_star_m,
        )

    @property
    def hover_throttle(self) -> float:
        return self.commander.hover_throttle

    @property
    def hover_thrust_n(self) -> float:
        return self.commander.hover_thrust_n
