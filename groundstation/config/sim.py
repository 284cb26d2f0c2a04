"""Configuration of the built-in simulator (world, vehicle physics, sensors, camera stream).

Owned by the simulator (drivers/sim); the ground station never reads it, except to fill the truth
fields of a report.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from groundstation.config.spec import param


class AutopilotPersonality(enum.Enum):
    """Which autopilot the emulator (drivers/sim/autopilot) behaves like."""

    ARDUPILOT = "ardupilot"
    PX4 = "px4"


@dataclass(frozen=True)
class AutopilotSimConfig:
    """The emulated autopilot (owned by drivers/sim/autopilot, helper MAVLINK).

    Parameter-like values are the autopilot's parameters at boot (the ground station can change them
    over MAVLink); the world's true thrust curve is separate, so MOT_THST_HOVER is only a start.
    """

    personality: AutopilotPersonality = param(AutopilotPersonality.ARDUPILOT,
                                              choices=tuple(AutopilotPersonality))
    system_id: int = param(1, lo=1, hi=254, doc="the autopilot's MAVLink system id")
    component_id: int = param(1, lo=1, hi=255, doc="the autopilot's component id")
    boot_time_s: float = param(0.0, lo=0.0, hi=1e6, unit="s",
                               doc="autopilot uptime when the world starts (time_boot_ms offset)")
    clock_rate: float = param(
        1.0, lo=0.2, hi=5.0,
        doc="rate of the clock the autopilot reports (time_boot_ms, TIMESYNC) against the "
            "world's: 1 = exact; 0.5 = ArduPilot SITL at half real time on a saturated machine "
            "(only its clock: the physics is not slowed)")
    estimator_ready_s: float = param(2.0, lo=0.0, hi=600.0, unit="s",
                                     doc="time after boot until the EKF is ready and arming is "
                                         "allowed (real SITL: about 25 s)")
    hover_throttle_param: float = param(
        0.39, lo=0.0, hi=0.9,
        doc="MOT_THST_HOVER / MPC_THR_HOVER at boot; 0 = the world's true hover throttle")
    spool_up_s: float = param(2.0, lo=0.0, hi=10.0, unit="s", doc="motors at idle after arming")
    input_tc_s: float = param(0.15, lo=0.0, hi=1.0, unit="s",
                              doc="attitude input shaping time constant (ArduPilot ATC_INPUT_TC): "
                                  "targets are smoothed before the attitude loop; 0 = off")
    disarm_delay_s: float = param(10.0, lo=0.0, hi=127.0, unit="s",
                                  doc="DISARM_DELAY: armed on the ground without thrust this long")
    guid_timeout_s: float = param(3.0, lo=0.1, hi=5.0, unit="s", doc="GUID_TIMEOUT at boot")
    guid_options: int = param(0, lo=0, hi=255,
                              doc="GUID_OPTIONS at boot (bit 3 = thrust as thrust)")
    angle_boost: int = param(1, choices=(0, 1), doc="ATC_ANGLE_BOOST at boot")
    fs_gcs_enable: int = param(0, lo=0, hi=7, doc="FS_GCS_ENABLE at boot (0 = off)")
    fs_gcs_timeout_s: float = param(5.0, lo=2.0, hi=120.0, unit="s", doc="FS_GCS_TIMEOUT at boot")
    gps: bool = param(True, doc="a position/velocity source: LOCAL_POSITION_NED, "
                                "GLOBAL_POSITION_INT and GUIDED available (False = like an indoor "
                                "vehicle)")
    wpnav_speed_up_cms: float = param(250.0, lo=10.0, hi=1000.0, unit="cm/s", doc="WPNAV_SPEED_UP")
    wpnav_speed_dn_cms: float = param(150.0, lo=10.0, hi=500.0, unit="cm/s", doc="WPNAV_SPEED_DN")
    land_speed_cms: float = param(50.0, lo=30.0, hi=200.0, unit="cm/s",
                                  doc="LAND_SPEED, the final descent below LAND_ALT_LOW")
    land_alt_low_m: float = param(10.0, lo=1.0, hi=100.0, unit="m", doc="LAND_ALT_LOW")
    px4_of_loss_t_s: float = param(1.0, lo=0.0, hi=60.0, unit="s", doc="PX4 COM_OF_LOSS_T")
    px4_obl_rc_act: int = param(0, lo=0, hi=7,
                                doc="PX4 COM_OBL_RC_ACT: 0 position / 1 altitude (hold), 4 land, "
                                    "5 hold; without position 0 falls back to altitude")
    px4_dl_loss_act: int = param(0, lo=0, hi=3,
                                 doc="PX4 NAV_DLL_ACT: 0 off, 1 hold, 2 return (as land), 3 land")
    control_rate_hz: float = param(100.0, lo=20.0, hi=1000.0, unit="Hz",
                                   doc="rate of the emulator's own controllers")
    home_lat_deg: float = param(-35.363261, lo=-90.0, hi=90.0, unit="deg")
    home_lon_deg: float = param(149.165230, lo=-180.0, hi=180.0, unit="deg")
    home_alt_m: float = param(584.0, lo=-500.0, hi=9000.0, unit="m")


class SegmentKind(enum.Enum):
    """Piece of the terrain profile (drivers/sim/terrain.py)."""

    FLAT = "flat"
    RAMP = "ramp"
    STEP = "step"


@dataclass(frozen=True)
class SegmentConfig:
    """One segment of the terrain profile, in the order travelled along the course."""

    kind: SegmentKind = param(SegmentKind.FLAT, choices=tuple(SegmentKind))
    length_m: float = param(10.0, lo=0.0, hi=10000.0, unit="m",
                            doc="horizontal run (flat, ramp); the last segment continues forever")
    slope_pct: float = param(0.0, lo=-200.0, hi=200.0, unit="%",
                             doc="ramp: rise per run x 100 (25 % is the paper's 14 deg); + rises")
    slope_deg: float = param(0.0, lo=-60.0, hi=60.0, unit="deg",
                             doc="ramp: slope angle instead of slope_pct (set only one of them)")
    height_m: float = param(0.0, lo=-50.0, hi=50.0, unit="m", doc="step: rise, + up")

    def __post_init__(self) -> None:
        if self.slope_pct != 0.0 and self.slope_deg != 0.0:
            raise ValueError("give either slope_pct or slope_deg, not both")
        if self.kind is not SegmentKind.RAMP and (self.slope_pct or self.slope_deg):
            raise ValueError(f"slope_pct / slope_deg only apply to a ramp, not a {self.kind.value}")
        if self.kind is not SegmentKind.STEP and self.height_m:
            raise ValueError(f"height_m only applies to a step, not a {self.kind.value}")

    @property
    def slope(self) -> float:
        """tan of the slope angle"""
        return math.tan(math.radians(self.slope_deg)) if self.slope_deg else self.slope_pct / 100.0


@dataclass(frozen=True)
class TextureConfig:
    """The random-contrast texture on the terrain (drivers/sim/texture.py)."""

    base_texel_m: float = param(1e-3, lo=1e-5, hi=1.0, unit="m", doc="texel of octave 0")
    octaves: int = param(5, lo=1, hi=7, doc="octaves per mip level")
    tile_px: int = param(128, choices=(32, 64, 128, 256), doc="tile of one octave")
    contrast_std: float = param(40.0, lo=1.0, hi=100.0, doc="intensity std, grey levels")
    mean: float = param(128.0, lo=20.0, hi=235.0, doc="mean intensity, grey levels")


@dataclass(frozen=True)
class TerrainConfig:
    """True terrain: a profile of planar segments along ``course_deg`` from the take-off point."""

    course_deg: float = param(0.0, lo=-180.0, hi=180.0, unit="deg",
                              doc="direction of the profile, from north")
    start_s_m: float = param(0.0, lo=0.0, hi=10000.0, unit="m",
                             doc="distance of the take-off point from the profile's start")
    segments: tuple[SegmentConfig, ...] = param((SegmentConfig(),),
                                                doc="profile (array of tables)")
    texture: TextureConfig = param(TextureConfig())

    def __post_init__(self) -> None:
        if not self.segments:
            raise ValueError("the terrain needs at least one segment")


@dataclass(frozen=True)
class SimVehicleConfig:
    """Physical truth of the simulated vehicle (paper eq. 1-4; defaults: an X4-flyer)."""

    mass_kg: float = param(0.0, lo=0.0, hi=50.0, unit="kg", doc="0 = vehicle.mass_kg")
    inertia_kg_m2: tuple[float, float, float] = param(
        (0.0081, 0.0081, 0.0142), doc="principal moments of inertia (FRD), kg m^2")
    hover_throttle: float = param(0.36, lo=0.05, hi=0.95,
                                  doc="TRUE hover throttle: thrust_max = m g / hover_throttle")
    motor_tau_s: float = param(0.04, lo=0.0, hi=0.5, unit="s", doc="first-order thrust lag")
    drag_n_s_per_m: tuple[float, float, float] = param(
        (0.25, 0.25, 0.15), doc="linear drag on the airspeed, body FRD axes, N/(m/s)")
    attitude_rate_hz: float = param(200.0, lo=200.0, hi=4000.0, unit="Hz",
                                    doc="inner attitude loop, rounded to a whole number of "
                                        "physics ticks (paper: 166 Hz on the vehicle's DSP)")
    attitude_bandwidth_rad_s: float = param(25.0, lo=2.0, hi=200.0, unit="rad/s",
                                            doc="natural frequency of the inner attitude loop")
    attitude_damping: float = param(0.9, lo=0.2, hi=3.0)
    yaw_bandwidth_rad_s: float = param(6.0, lo=0.5, hi=100.0, unit="rad/s")
    torque_max_nm: tuple[float, float, float] = param((1.0, 1.0, 0.25),
                                                      doc="torque limits, N m")
    gear_height_m: float = param(0.08, lo=0.0, hi=2.0, unit="m",
                                 doc="centre of mass (and camera) above the feet")
    arm_m: float = param(0.23, lo=0.0, hi=5.0, unit="m", doc="rotor distance from the centre")
    friction_mu: float = param(0.6, lo=0.0, hi=2.0,
                               doc="Coulomb friction of the feet on the terrain (static = sliding)")
    start_yaw_deg: float = param(0.0, lo=-180.0, hi=180.0, unit="deg")
    battery_cells: int = param(3, lo=1, hi=14)
    battery_capacity_mah: float = param(2200.0, lo=100.0, hi=100000.0, unit="mAh")
    current_hover_a: float = param(9.0, lo=0.0, hi=500.0, unit="A", doc="current in hover")


@dataclass(frozen=True)
class DropoutConfig:
    """A scripted video cut: no frame is delivered whose capture falls in [t_s, t_s + duration)."""

    t_s: float = param(0.0, lo=0.0, unit="s")
    duration_s: float = param(2.0, lo=0.0, hi=3600.0, unit="s")


VIDEO_FAULTS = ("freeze", "stuck", "black")


@dataclass(frozen=True)
class VideoFaultConfig:
    """A scripted camera fault over [t_s, t_s + duration): frames keep coming, but "freeze"
    repeats the last image exactly (a stuck encoder), "stuck" shows the view of the fault's start
    with fresh sensor noise (a stuck camera behind a live encoder), "black" is a covered lens."""

    kind: str = param("freeze", choices=VIDEO_FAULTS)
    t_s: float = param(0.0, lo=0.0, unit="s")
    duration_s: float = param(2.0, lo=0.0, hi=3600.0, unit="s")


@dataclass(frozen=True)
class SimCameraConfig:
    """The true camera and its video link."""

    file: str = param("", doc="camera TOML of the TRUE camera; empty = the ground station's camera")
    rate_hz: float = param(25.0, lo=1.0, hi=400.0, unit="Hz", doc="capture rate (paper: 25 Hz)")
    latency_s: float = param(0.08, lo=0.0, hi=2.0, unit="s", doc="capture to delivery")
    jitter_s: float = param(0.004, lo=0.0, hi=0.5, unit="s", doc="std of the delivery jitter")
    drop_prob: float = param(0.0, lo=0.0, hi=1.0, doc="probability a frame is lost")
    dropouts: tuple[DropoutConfig, ...] = param((), doc="scripted video cuts")
    faults: tuple[VideoFaultConfig, ...] = param((), doc="scripted camera faults")
    noise_std: float = param(2.0, lo=0.0, hi=50.0, doc="sensor noise, grey levels")
    exposure_s: float = param(0.0, lo=0.0, hi=0.1, unit="s", doc="motion blur (0 = off)")
    blur_samples: int = param(4, lo=2, hi=32, doc="poses averaged over the exposure")
    lod_bias: float = param(0.0, lo=-2.0, hi=4.0, doc="texture level bias (+ = blurrier)")
    jpeg_quality: int = param(90, lo=10, hi=100, doc="MJPEG stream quality")


@dataclass(frozen=True)
class GustConfig:
    """A discrete (1 - cos) gust."""

    t_s: float = param(0.0, lo=0.0, unit="s", doc="start")
    duration_s: float = param(2.0, lo=0.01, hi=600.0, unit="s")
    peak_ned_mps: tuple[float, float, float] = param((1.0, 0.0, 0.0), doc="peak wind, NED, m/s")


@dataclass(frozen=True)
class WindConfig:
    mean_ned_mps: tuple[float, float, float] = param((0.0, 0.0, 0.0), doc="steady wind, NED")
    turbulence_std_mps: float = param(0.0, lo=0.0, hi=20.0, unit="m/s",
                                      doc="horizontal turbulence (first-order Markov) std")
    turbulence_vertical_std_mps: float = param(0.0, lo=0.0, hi=10.0, unit="m/s")
    turbulence_tau_s: float = param(2.0, lo=0.05, hi=100.0, unit="s", doc="correlation time")
    gusts: tuple[GustConfig, ...] = param((), doc="discrete gusts")


@dataclass(frozen=True)
class SensorsConfig:
    """Noise of the autopilot's sensor outputs (per reading)."""

    gyro_noise_rad_s: float = param(0.004, lo=0.0, hi=1.0, unit="rad/s")
    gyro_bias_rad_s: float = param(0.002, lo=0.0, hi=0.5, unit="rad/s", doc="initial bias std")
    gyro_bias_walk_rad_s2: float = param(1e-4, lo=0.0, hi=0.1, doc="bias random walk, per sqrt(s)")
    accel_noise_mps2: float = param(0.04, lo=0.0, hi=5.0, unit="m/s^2")
    accel_bias_mps2: float = param(0.03, lo=0.0, hi=2.0, unit="m/s^2", doc="initial bias std")
    attitude_error_deg: float = param(0.3, lo=0.0, hi=20.0, unit="deg",
                                      doc="std of the AHRS attitude error (first-order Markov)")
    attitude_error_tau_s: float = param(20.0, lo=0.1, hi=1000.0, unit="s")
    velocity_noise_mps: float = param(0.05, lo=0.0, hi=5.0, unit="m/s")
    velocity_bias_mps: float = param(0.02, lo=0.0, hi=5.0, unit="m/s",
                                     doc="std of a slowly varying velocity error")
    velocity_bias_tau_s: float = param(30.0, lo=0.1, hi=1000.0, unit="s")
    velocity_scale_error: float = param(0.0, lo=-0.5, hi=0.5,
                                        doc="the velocity reads (1 + this) times the true one (an "
                                            "EKF's scale error: ArduPilot's read -0.05); the "
                                            "position is not affected")
    position_noise_m: float = param(0.05, lo=0.0, hi=50.0, unit="m")
    position_drift_m: float = param(0.1, lo=0.0, hi=100.0, unit="m",
                                    doc="std of a slowly varying position error")
    position_drift_tau_s: float = param(60.0, lo=0.1, hi=10000.0, unit="s")
    battery_noise_v: float = param(0.01, lo=0.0, hi=1.0, unit="V")


class PilotEventKind(enum.StrEnum):
    """What the scripted pilot does (the emulator acts on it, as on an RC switch)."""

    MODE = "mode"
    ARM = "arm"
    DISARM = "disarm"


@dataclass(frozen=True)
class PilotEventConfig:
    t_s: float = param(0.0, lo=0.0, unit="s")
    kind: PilotEventKind = param(PilotEventKind.MODE, choices=tuple(PilotEventKind))
    value: str = param("", doc="mode name for kind = mode (e.g. ALT_HOLD)")


class LinkFaultKind(enum.StrEnum):
    """What the emulated autopilot's radio does during a scripted link fault."""

    TELEMETRY = "telemetry"
    """the streamed telemetry (attitude, IMU, position, ...) stops; HEARTBEAT, COMMAND_ACK and
    parameters still flow (a stalled stream scheduler, a saturated radio)"""
    SILENT = "silent"
    """nothing in either direction (the radio is out of range)"""
    HEARTBEAT = "heartbeat"
    """the HEARTBEAT stops, everything else flows (its scheduler stalled; the ground station's
    liveness counts every valid message, so this is no link loss)"""
    POSITION = "position"
    """the position and velocity stop (LOCAL_POSITION_NED, GLOBAL_POSITION_INT: a GPS loss),
    attitude, IMU and everything else flow"""


@dataclass(frozen=True)
class LinkFaultConfig:
    """A scripted MAVLink fault over [t_s, t_s + duration) of simulated time."""

    kind: LinkFaultKind = param(LinkFaultKind.TELEMETRY, choices=tuple(LinkFaultKind))
    t_s: float = param(0.0, lo=0.0, unit="s")
    duration_s: float = param(2.0, lo=0.0, hi=3600.0, unit="s")


@dataclass(frozen=True)
class SimConfig:
    seed: int = param(1, lo=0, doc="seed of every random generator in the simulator")
    physics_rate_hz: float = param(400.0, lo=200.0, hi=4000.0, unit="Hz", doc="physics tick")
    duration_s: float = param(0.0, lo=0.0, hi=86400.0, unit="s",
                              doc="suggested length of a run of this scenario (0 = the runner's)")
    vehicle: SimVehicleConfig = param(SimVehicleConfig())
    terrain: TerrainConfig = param(TerrainConfig())
    camera: SimCameraConfig = param(SimCameraConfig())
    wind: WindConfig = param(WindConfig())
    sensors: SensorsConfig = param(SensorsConfig())
    pilot_events: tuple[PilotEventConfig, ...] = param((), doc="scripted pilot actions")
    link_faults: tuple[LinkFaultConfig, ...] = param((), doc="scripted MAVLink faults")
    autopilot: AutopilotSimConfig = param(AutopilotSimConfig())
