"""One config, the truth for geometry, calibration and every core's parameters.

The file is a ROS 2 parameter YAML (``/node: ros__parameters:`` layout), so the
nodes load it with ``--params-file`` and the ROS-free cores read the very same
file here. Camera geometry lives under ``/**`` (shared by every node); the
other sections live under the node that owns them.

Every field carries its unit in its name, a range and a description in its
metadata; nodes build their ``ParameterDescriptor`` from that metadata, and
``__post_init__`` refuses out-of-range values with the name and the value
(``section``). The camera's section is ``camera.geometry.CameraGeometry``; the files
are found, merged and checked in ``param_files``.
"""

from __future__ import annotations

from dataclasses import MISSING, dataclass, field, fields
from pathlib import Path
from typing import Any, Mapping, TypeVar

from gap_tracking import graph
from gap_tracking.errors import ConfigError
from gap_tracking.camera.geometry import CameraGeometry
from gap_tracking.param_files import (ConfigPaths, default_config_path, merged_layers,
                                      overlay_paths)
from gap_tracking.section import Section, param


@dataclass(frozen=True)
class RendererParams(Section):
    """Physics-shaped parameters of the synthetic near-infrared camera.

    Radiance is in units of the 8-bit full scale at the configured exposure
    (1.0 = 255 DN before noise). Lengths are mm on the workpiece.
    """

    pool_peak: float = param(0.70, 0.0, 10.0, "radiance of the pool next to the keyhole")
    pool_front_mm: float = param(0.32, 0.01, 5.0, "e-folding length of the pool ahead")
    pool_back_mm: float = param(0.90, 0.01, 20.0, "e-folding length of the pool tail behind")
    pool_half_width_mm: float = param(0.45, 0.01, 5.0, "pool half width at the keyhole")
    ridge_peak: float = param(0.50, 0.0, 10.0, "radiance of the heated gap ridge at the keyhole")
    gap_width_mm: float = param(0.10, 0.01, 2.0, "gap width = FWHM of the ridge")
    ridge_decay_mm: float = param(0.90, 0.01, 20.0, "e-folding length of the ridge ahead")
    ridge_heat_range_mm: float = param(0.45, 0.01, 10.0,
                                       "beam-to-gap distance over which the gap heats up")
    keyhole_radius_mm: float = param(0.10, 0.01, 2.0, "mean keyhole radius (beam 0.2 mm)")
    keyhole_fluct: float = param(0.12, 0.0, 0.9, "relative std of the keyhole radius")
    ridge_wander_mm: float = param(0.012, 0.0, 1.0,
                                   "std of the ridge centre's wander (melt flow, edge waviness)")
    tip_length_mm: float = param(0.14, 0.0, 2.0, "length of the sharp front point")
    tip_lean: float = param(0.85, 0.0, 1.5, "how far the point leans toward the gap (1 = on it)")
    tip_wander_mm: float = param(0.055, 0.0, 1.0, "std of the point's lateral wander")
    process_corr_frames: float = param(1.0, 0.0, 1000.0,
                                       "correlation time of keyhole fluctuation (frames)")
    spatter_rate: float = param(0.2, 0.0, 50.0, "mean number of spatter droplets per frame")
    spatter_peak: float = param(1.6, 0.0, 10.0, "mean radiance of a droplet")
    plume_peak: float = param(0.10, 0.0, 5.0, "mean radiance of the vapour plume haze")
    plume_sigma_mm: float = param(0.45, 0.01, 10.0, "size of the plume haze")
    plume_flicker: float = param(0.5, 0.0, 5.0, "relative std of the plume intensity")
    read_noise_dn: float = param(2.0, 0.0, 100.0, "sensor read noise (DN)")
    shot_dn_per_dn: float = param(0.25, 0.0, 100.0, "shot-noise variance per DN of signal")
    prnu: float = param(0.02, 0.0, 0.5, "fixed-pattern gain non-uniformity (relative std)")
    dsnu_dn: float = param(1.5, 0.0, 100.0, "fixed-pattern offset non-uniformity (DN)")
    dark_dn: float = param(6.0, 0.0, 255.0, "dark level (DN)")
    camera_seed: int = param(7, 0, 2**31 - 1, "seed of this camera's fixed-pattern noise")
    exposure_gain: float = param(1.0, 0.01, 100.0, "the sensor's gain x exposure time, "
                                 "relative (an auto-exposure step: 0.8, 1.2)")


@dataclass(frozen=True)
class ReferenceMeasurementParams(Section):
    """The paper's own measurement (P1 peak, P2 keyhole front point, integer pixels)."""

    keyhole_threshold_dn: int = param(250, 1, 255, "gray level that belongs to the keyhole")


@dataclass(frozen=True)
class MeasurementParams(Section):
    """The production measurement (gap_tracking.measurement.robust)."""

    ridge_width_mm: float = param(0.10, 0.01, 5.0, "expected ridge width (FWHM) = the gap's "
                                  "width; the width check is relative to it")
    band_half_rows: int = param(2, 0, 50, "rows either side of the P1 row in the P1 band")
    search_mm: float = param(0.29, 0.05, 20.0, "the P1 peak is looked for within +-this of "
                             "where the ridge was last found (of the beam at first, and "
                             "when lost): how far the seam may move between frames")
    track_window: bool = param(True, doc="the P1 search window follows the ridge found "
                               "(false: it stays centred on the beam)")
    track_lost_frames: int = param(30, 1, 1000000, "frames without a ridge after which the "
                                   "search window goes back to the beam")
    min_ridge_snr: float = param(8.0, 0.0, 1000.0, "ridge strength over noise for a valid P1")
    min_ridge_contrast: float = param(0.08, 0.0, 1.0,
                                      "smallest ridge height over its surroundings (x the "
                                      "exposure level: the keyhole core's, full scale when it "
                                      "saturates)")
    keyhole_level: float = param(0.98, 0.1, 1.0, "fraction of the exposure level (the "
                                 "keyhole core's median, full scale when it saturates) that "
                                 "is keyhole")
    keyhole_min_px: int = param(30, 1, 100000, "smallest keyhole region (pixels)")
    keyhole_patch_mm: float = param(0.45, 0.05, 10.0, "half-size of the keyhole patch")
    tip_rows: int = param(2, 1, 50, "foremost keyhole rows averaged into the front point")
    p1_std_mm: float = param(0.012, 1e-4, 10.0, "trust in P1: its error std")
    p2_std_mm: float = param(0.06, 1e-4, 10.0, "trust in P2: its error std")
    gate_mm: float = param(0.20, 1e-3, 10.0, "largest P1-P2 disagreement of a valid frame")
    ambiguity_ratio: float = param(0.6, 0.0, 1.0,
                                   "a second P1 peak this strong makes P1 ambiguous")
    allow_p1_only: bool = param(True, doc="use P1 alone when the keyhole point is missing")
    allow_p2_only: bool = param(False, doc="use P2 alone when the ridge is missing")
    min_ridge_width_ratio: float = param(0.3, 0.0, 1.0, "a P1 peak narrower than this x "
                                         "ridge_width_mm is no gap (a spatter streak)")
    max_ridge_width_ratio: float = param(2.0, 1.0, 100.0, "a P1 peak wider than this x "
                                         "ridge_width_mm is no gap (a tack weld or a bead "
                                         "on the P1 row, a closed gap's glow)")
    edge_step_frames: int = param(300, 0, 1000000, "frames the plates' brightness step "
                                  "across the gap (edge mismatch) is averaged over, to take "
                                  "its pull out of the ridge's centre; 0 = no correction")


@dataclass(frozen=True)
class FilterParams(Section):
    """The particle filter, its model (Eq. 13-15) and the Kalman baseline."""

    algorithm: str = param("rao_blackwell", doc="rao_blackwell (each particle a Kalman filter "
                           "on the linear part) or bootstrap (the paper's sampled states)",
                           choices=("rao_blackwell", "bootstrap"))
    n_particles: int = param(100, 2, 1_000_000, "number of particles N")
    resampling: str = param("residual",
                            doc="residual (paper), systematic, stratified, multinomial",
                            choices=("residual", "systematic", "stratified", "multinomial"))
    ess_threshold: float = param(1.0, 1e-3, 1.0,
                                 "resample when ESS < this x N (1 = every frame, as the paper)")
    accel_std_mm_s2: float = param(60.0, 1e-6, 1e6, "std of W, the seam's lateral acceleration")
    meas_std_mm: float = param(0.015, 1e-5, 10.0, "scale of the measurement noise M")
    meas_dof: float = param(9.0, 0.0, 1000.0, "Student-t dof of M (0 = Gaussian likelihood)")
    pos_std_mm: float = param(0.0, 0.0, 1.0,
                              "position noise per frame (robot path jitter; random walk)")
    jump_prob: float = param(0.0, 0.0, 0.5, "per-frame probability of a step in the seam")
    jump_mm: float = param(0.15, 1e-4, 10.0, "std of such a step")
    init_range_mm: float = param(0.5, 1e-4, 10.0, "x1 drawn uniformly in +-this at k = 0")
    init_rate_mm_s: float = param(1.0, 0.0, 1000.0, "x2 drawn uniformly in +-this at k = 0")
    max_dt_s: float = param(0.05, 1e-5, 10.0, "longest time step taken as one step")
    vibration_hz: float = param(0.0, 0.0, 500.0,
                                "the robot's known vibration mode (0 = none, the paper's model)")
    vibration_std_mm: float = param(0.015, 1e-5, 10.0, "stationary std of that mode")
    vibration_damping: float = param(0.005, 1e-4, 1.0, "damping ratio of that mode")
    find_vibration: bool = param(True, doc="find a vibration mode in the measurements and "
                                           "add it to the model (when none is configured)")
    vibration_min_hz: float = param(8.0, 0.1, 10000.0, "lowest frequency searched (and at "
                                    "least where a mode makes two cycles in a look)")
    vibration_max_hz: float = param(200.0, 0.1, 10000.0, "highest frequency searched")
    vibration_snr: float = param(50.0, 2.0, 1e9, "a spectral peak this many times the band's "
                                                 "median power counts")
    vibration_min_amplitude_ratio: float = param(0.25, 0.0, 100.0, "a mode found is "
                                                 "modelled when its amplitude is at least "
                                                 "this x the measurement's noise std")
    vibration_window_frames: int = param(256, 16, 65536, "frames per look that keeps a "
                                         "vibration mode found (and may find one)")
    vibration_first_window_frames: int = param(80, 16, 65536, "frames per quick look "
                                               "(least-squares sinusoids, one every 8 "
                                               "frames) that finds a vibration mode first")
    vibration_delay_frames: int = param(8, 0, 4096, "a vibration mode found, refined or "
                                        "lost at frame k is applied at frame k + this, in "
                                        "every run; the node runs the looks in a process "
                                        "of their own (0: inline, on the frame that "
                                        "decides)")
    recover_sigma: float = param(10.0, 1.0, 1e6, "a measurement this many spreads off is lost")
    recover_frames: int = param(5, 1, 100000, "re-draw the particles after this many lost frames")
    max_abs_measurement_mm: float = param(5.0, 0.0, 1000.0,
                                          "a measured deviation beyond this is no "
                                          "measurement (NaN): it cannot be in the image")
    reacquire_frames: int = param(3, 1, 1000, "after coast_s unobserved: consecutive "
                                  "agreeing measurements to start over from (1: the first)")
    reacquire_spread_mm: float = param(0.08, 0.0, 10.0, "... agreeing within this spread")
    coast_s: float = param(0.03, 0.0, 10.0,
                           "an estimate stays valid this long after the last valid "
                           "measurement; then NaN until one comes, around which the "
                           "particles are re-drawn")
    coast_curve_frames: int = param(100, 0, 100000, "while coasting, the seam goes on "
                                    "curving as the filter's rate changed over this many "
                                    "frames before (0: a straight line, the paper's model)")
    accel_follow_ratio: float = param(0.0, 0.0, 1000.0, "the acceleration noise is at "
                                      "least this many times the seam's RMS acceleration "
                                      "(the slope of the filter's rate over "
                                      "coast_curve_frames; 0, the default: accel_std_mm_s2 "
                                      "always; 3 follows a strongly curved seam, open loop)")
    confirm_sigma: float = param(5.0, 0.0, 1e6, "a measurement this many spreads (the "
                                 "prediction's and the noise scale's) from the prediction "
                                 "is held a frame, until the next says step or outlier "
                                 "(0: off)")
    confirm_spread_mm: float = param(0.04, 0.0, 10.0, "... a step when the next "
                                     "measurement is within this of the held one")
    seed: int = param(1, 0, 2**31 - 1, "seed of the filter's generator")
    run_kf: bool = param(True, doc="also run the Kalman filter baseline (/gap/estimate_kf)")


@dataclass(frozen=True)
class CompensatorParams(Section):
    """The BP compensator at run time."""

    enabled: bool = param(True, doc="add the BP correction to the PF estimate")
    weights: str = param("bp_compensator.json",
                         doc="weights file (relative paths: next to the config file)")
    fallback_to_pf: bool = param(True, doc="missing/corrupt weights: warn and run PF only")
    gate: bool = param(True, doc="apply the correction only while the filter's innovations "
                                 "look as on the training frames (weights that record them)")
    gate_on_ratio: float = param(1.3, 1.0, 100.0, "full correction up to this x the training "
                                                  "frames' slow innovation RMS")
    gate_off_ratio: float = param(1.6, 1.0, 100.0, "no correction from this x it (a fade "
                                                   "between)")
    gate_tau_frames: float = param(300.0, 1.0, 1e6, "smoothing of the gate's statistic (frames)")
    gate_spike_ratio: float = param(4.0, 1.0, 1000.0, "a transient (slow innovation beyond this "
                                                      "x it) stops the correction at once")

    def __post_init__(self) -> None:
        super().__post_init__()
        if not self.gate_on_ratio < self.gate_off_ratio < self.gate_spike_ratio:
            raise ConfigError(f"CompensatorParams: gate_on_ratio ({self.gate_on_ratio}) < "
                              f"gate_off_ratio ({self.gate_off_ratio}) < gate_spike_ratio "
                              f"({self.gate_spike_ratio}) must hold")


@dataclass(frozen=True)
class CommandParams(Section):
    """The offset command law (gap_tracking.command.controller)."""

    # Gains and limits are live: set through the node's parameter services while it runs,
    # checked like a parameter file, effective from the next frame.
    kp_per_s: float = param(60.0, 0.0, 10000.0, "proportional gain: mm/s per mm of deviation",
                            live=True)
    ki_per_s2: float = param(600.0, 0.0, 1e6, "integral gain: mm/s per mm.s", live=True)
    offset_gain: float = param(0.9, 0.0, 1.5,
                               "goal = head(frame stamp) + this x deviation + predicted motion",
                               live=True)
    lead_dead_time_s: float = param(0.004, 0.0, 1.0,
                                    "robot interface dead time the goal is predicted over",
                                    live=True)
    max_lead_s: float = param(0.05, 0.0, 1.0,
                              "longest horizon (frame age + dead time) the goal is predicted",
                              live=True)
    rate_window_frames: int = param(20, 3, 1000, "frames the seam rate is fitted over")
    max_seam_rate_mm_s: float = param(5.0, 0.0, 1000.0,
                                      "the predicted seam rate is limited to this", live=True)
    rate_fit_max_rms_mm: float = param(0.01, 0.0, 10.0,
                                       "no rate when the window's positions scatter more "
                                       "than this about their line (a step)", live=True)
    source: str = param("path", doc="path: steer by /gap/path_position (the estimator uses "
                        "head feedback); deviation: by /gap/estimate + /welding_head/position",
                        choices=("path", "deviation"))
    deadband_mm: float = param(0.005, 0.0, 1.0, "no correction below this deviation",
                               live=True)
    max_velocity_mm_s: float = param(20.0, 0.0, 1000.0, "largest commanded lateral velocity",
                                     live=True)
    max_accel_mm_s2: float = param(5000.0, 0.0, 1e6, "largest change of velocity per second",
                                   live=True)
    max_offset_mm: float = param(2.0, 0.0, 100.0, "largest commanded offset from the path",
                                 live=True)
    watchdog_s: float = param(
        0.05, 0.001, 10.0, "stop moving after this long without a valid estimate; never "
        "steer by a frame older than this", live=True)
    twist_position_gain_per_s: float = param(
        20.0, 0.0, 1000.0, "cmd_twist: mm/s added per mm the head (its newest feedback) "
        "lags the setpoint, so a velocity-driven axis does not drift from it", live=True)
    deadline_s: float = param(0.0, 0.0, 10.0, "QoS deadline offered on the command topics "
                              "(0: none); a robot side that requests one learns of a silent "
                              "command node")
    publish_twist: bool = param(True, doc="publish /welding_head/cmd_twist (TwistStamped)")
    publish_offset: bool = param(True, doc="publish /welding_head/cmd_offset (PointStamped)")
    command_frame_id: str = param("tool0", doc="frame_id of the command messages")
    hardware_id: str = param("welding_head", doc="the axis the commands drive: the "
                             "hardware_id of the command node's /diagnostics")


@dataclass(frozen=True)
class ServoParams(Section):
    """The simulated lateral servo axis (gap_tracking.servo.model)."""

    dead_time_s: float = param(0.004, 0.0, 1.0, "robot interface cycle: command to motion")
    time_constant_s: float = param(0.005, 1e-4, 10.0, "first-order lag of the axis")
    max_velocity_mm_s: float = param(50.0, 0.0, 10000.0, "axis velocity limit")
    travel_mm: float = param(5.0, 0.0, 1000.0, "axis travel limit (either side)")
    substep_s: float = param(0.0005, 1e-5, 0.01, "integration step")
    publish_rate_hz: float = param(1000.0, 1.0, 10000.0,
                                   "feedback cycle: positions per second of frame time")
    command_timeout_s: float = param(0.02, 0.0, 10.0,
                                     "stop (velocity 0) when the last command is older "
                                     "than this, as a robot interface does; 0 = never")
    input: str = param("offset", doc="which command to obey: offset or twist",
                       choices=("offset", "twist"))
    clock: str = param("stamps", doc="stamps: the axis runs in frame time, advanced by the "
                       "command stamps (lock-step, bags); system: on the system clock, a "
                       "publish_rate_hz timer advances it and commands act on arrival",
                       choices=("stamps", "system"))


@dataclass(frozen=True)
class FrameIds(Section):
    """The frames the tracker's messages are stamped in (REP 103: x forward, y left, z up).

    ``seam``: fixed to the welding head at the beam's point on the workpiece; x along the
    weld (the direction of advance), y across the seam (the measured deviation's axis,
    toward larger columns of the weld-oriented image), z = x cross y, out of the
    workpiece toward the camera. With the default mounting (advance down, no mirror) it
    is the camera's optical frame with x and y exchanged and z reversed; docs/architecture.md
    has it for every mounting. ``base``: the robot's frame whose y is the lateral axis the
    offset commands act on (the head position and the gap's path position are y in it).
    """

    seam: str = param("gap_seam", doc="frame of the measured deviation, the gap's width, the "
                      "estimate and the ground truth (y across the seam)")
    base: str = param("base_link", doc="frame of the head position and the gap's path "
                      "position (y along the robot's lateral correction axis)")


T = TypeVar("T")


@dataclass(frozen=True)
class Config:
    """Every section of the config file, validated."""

    camera: CameraGeometry = field(default_factory=CameraGeometry)
    frames: FrameIds = field(default_factory=FrameIds)
    renderer: RendererParams = field(default_factory=RendererParams)
    reference: ReferenceMeasurementParams = field(default_factory=ReferenceMeasurementParams)
    measurement: MeasurementParams = field(default_factory=MeasurementParams)
    filter: FilterParams = field(default_factory=FilterParams)
    compensator: CompensatorParams = field(default_factory=CompensatorParams)
    command: CommandParams = field(default_factory=CommandParams)
    servo: ServoParams = field(default_factory=ServoParams)
    source: str = "<defaults>"


# Where each section lives in the ROS parameter file: (node, prefix).
SECTIONS: dict[str, tuple[str, str]] = {
    "camera": ("/**", "camera"),
    "frames": ("/**", "frames"),
    "renderer": ("/weld_sim", "renderer"),
    "reference": ("/gap_measurement", "reference"),
    "measurement": ("/gap_measurement", "measurement"),
    "filter": ("/gap_estimator", "filter"),
    "compensator": ("/gap_estimator", "compensator"),
    "command": ("/offset_command", "command"),
    "servo": ("/servo_sim", "servo"),
}


def _build(cls: type[T], values: Mapping[str, Any], where: str) -> T:
    known = {f.name: f for f in fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(values) - set(known))
    if cls is CameraGeometry and "p1_row_px" in unknown:
        raise ConfigError(f"{where}.p1_row_px is now p1_ahead_px: the P1 row's distance "
                          f"ahead of the keyhole (p1_row_px - beam_row_px; 45 by default)")
    if unknown:
        raise ConfigError(f"{where}: unknown parameter(s) {', '.join(unknown)}")
    kwargs: dict[str, Any] = {}
    for name, value in values.items():
        default = known[name].default
        expected = type(default) if default is not MISSING else object
        if expected is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if expected is not object and not isinstance(value, expected):
            raise ConfigError(f"{where}.{name} must be {expected.__name__}, got {value!r}")
        kwargs[name] = value
    return cls(**kwargs)


def load_config(path: ConfigPaths = None) -> Config:
    """Load the default config, then overlay ``path`` (any subset of it; several files:
    each in turn, the later winning). Its ``source`` is the last file. A section's
    parameter under a node that does not read it is a ConfigError (``check_placement``)."""
    merged = merged_layers(path, owners={prefix: node for node, prefix in SECTIONS.values()},
                           nodes=[f"/{n}" for n in graph.NODES])
    sections: dict[str, Any] = {}
    for attr, (node, prefix) in SECTIONS.items():
        params = merged.get(node, {})
        values = {k[len(prefix) + 1:]: v for k, v in params.items() if k.startswith(prefix + ".")}
        cls = {f.name: f for f in fields(Config)}[attr].default_factory  # type: ignore[misc]
        sections[attr] = _build(cls, values, f"{node}:{prefix}")  # type: ignore[arg-type]
    overlays = overlay_paths(path)
    return Config(**sections, source=str(overlays[-1] if overlays else default_config_path()))


def resolve_beside(config: Config | None, name: str) -> Path:
    """A file named in the config (the BP weights): absolute as is; relative, next to the
    config file that set it (the user's file, if the file is there), else in the default
    config folder. ``config`` None: no user file (a node started with its parameters
    alone)."""
    path = Path(name)
    if path.is_absolute():
        return path
    if config is not None and config.source != "<defaults>":
        beside = Path(config.source).resolve().parent / path
        if beside.exists():
            return beside
    return default_config_path().parent / path
