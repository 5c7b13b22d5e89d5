"""One typed config per stage, and `Mission`, the aggregate read from missions/*.yaml.

Units: metres, seconds, degrees where the name says `_deg`. Defaults follow the seed paper
(Figure 10 for map and detector, Section 7 for the camera and the disparity noise model).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from navcore.errors import MissionError

Positive = Annotated[float, Field(gt=0)]
NonNegative = Annotated[float, Field(ge=0)]
XY = tuple[float, float]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


# --------------------------------------------------------------------------- terrain
class PlaneConfig(_Strict):
    """A tilted plane through the terrain centre: `slope_deg`, downhill towards `aspect_deg`
    (0 = +x / east, 90 = +y / north)."""

    slope_deg: Annotated[float, Field(ge=0, lt=80)] = 0.0
    aspect_deg: float = 0.0


class UndulationConfig(_Strict):
    """Low-frequency undulation: sum of `octaves` random sinusoids, RMS `amplitude` [m]."""

    amplitude: NonNegative = 0.2
    wavelength: Positive = 10.0
    octaves: Annotated[int, Field(ge=1, le=8)] = 3


class CraterConfig(_Strict):
    """A bowl crater of `radius` [m] and `depth` [m] with a raised rim of `rim_height` [m]
    and `rim_width` [m] (Gaussian). `wall_deg` > 0 gives a Victoria-like steep wall."""

    x: float
    y: float
    radius: Positive
    depth: NonNegative = 1.0
    rim_height: NonNegative = 0.3
    rim_width: Positive = 2.0
    wall_deg: Annotated[float, Field(ge=0, lt=80)] = 0.0


class SizeFrequencyConfig(_Strict):
    """Power-law rock size-frequency: N(>D) ∝ D^-exponent, D in [d_min, d_max] [m]."""

    d_min: Positive = 0.1
    d_max: Positive = 0.6
    exponent: Positive = 2.5

    @model_validator(mode="after")
    def _order(self) -> "SizeFrequencyConfig":
        if self.d_max < self.d_min:
            raise ValueError(f"d_max ({self.d_max}) must be >= d_min ({self.d_min})")
        return self


class RockFieldConfig(_Strict):
    """Half-sphere rocks (height = diameter / 2), non-overlapping, `density` [rocks/m²].
    Either a fixed `diameter` [m] or a size-frequency distribution `sfd`."""

    density: NonNegative = 0.2
    diameter: Positive | None = None  # 0.3 m when neither diameter nor sfd is given
    sfd: SizeFrequencyConfig | None = None
    margin: NonNegative = 0.05
    region: tuple[float, float, float, float] | None = None  # xmin, ymin, xmax, ymax [m]

    @model_validator(mode="after")
    def _one_size(self) -> "RockFieldConfig":
        if self.sfd is not None and self.diameter is not None:
            raise ValueError("give either 'diameter' or 'sfd', not both")
        if self.sfd is None and self.diameter is None:
            object.__setattr__(self, "diameter", 0.3)
        return self


class TerrainConfig(_Strict):
    """A DEM file (`dem`, relative to the mission file) or a generator (`size` and features).

    `resolution` [m/cell] and `origin` (world x, y of the centre of cell [0, 0]) apply to both.
    """

    dem: str | None = None
    resolution: Positive = 0.02
    origin: XY = (0.0, 0.0)
    size: XY | None = None
    base_height: float = 0.0
    plane: PlaneConfig | None = None
    undulation: UndulationConfig | None = None
    craters: list[CraterConfig] = []
    rocks: RockFieldConfig | list[RockFieldConfig] | None = None  # several fields allowed
    seed: int = 0

    @model_validator(mode="after")
    def _source(self) -> "TerrainConfig":
        generated = self.size is not None
        if self.dem is None and not generated:
            raise ValueError("give either 'dem' (a file) or 'size' [x, y] for a generated terrain")
        if self.dem is not None and generated:
            raise ValueError("give either 'dem' or 'size', not both")
        if generated and min(self.size) <= 0:
            raise ValueError(f"size must be positive (got {self.size})")
        return self


# --------------------------------------------------------------------------- flight
class LinePattern(_Strict):
    """A straight line of `length` [m] through `center`, heading `heading_deg` or random."""

    kind: Literal["line"]
    center: XY
    length: Positive
    heading_deg: float | None = None
    height: Positive = 5.5


class LawnmowerPattern(_Strict):
    """Back-and-forth lines over a rectangle [xmin, ymin, xmax, ymax] or a circle [x, y, r],
    `spacing` [m] apart, at `height` [m] above terrain; lines run along `heading_deg`."""

    kind: Literal["lawnmower"]
    rect: tuple[float, float, float, float] | None = None
    circle: tuple[float, float, Positive] | None = None
    spacing: Positive = 4.0
    heading_deg: float = 0.0
    height: Positive = 5.5

    @model_validator(mode="after")
    def _area(self) -> "LawnmowerPattern":
        if (self.rect is None) == (self.circle is None):
            raise ValueError("give exactly one of 'rect' or 'circle'")
        return self


class FlightConfig(_Strict):
    """Waypoints [x, y, h] (h = height above the terrain below [m]) or a pattern, flown at
    `speed` [m/s] while the camera takes `frame_rate` [frames/s]."""

    waypoints: list[tuple[float, float, Positive]] | None = None
    pattern: Annotated[LinePattern | LawnmowerPattern, Field(discriminator="kind")] | None = None
    speed: Positive = 1.0
    frame_rate: Positive = 2.0
    hover_s: NonNegative = 0.0  # stereo mode: hover at every waypoint, the first included [s]
    seed: int = 0

    @model_validator(mode="after")
    def _path(self) -> "FlightConfig":
        if (self.waypoints is None) == (self.pattern is None):
            raise ValueError("give exactly one of 'waypoints' or 'pattern'")
        if self.waypoints is not None and len(self.waypoints) < 1:
            raise ValueError("waypoints must hold at least one [x, y, h]")
        return self


# --------------------------------------------------------------------------- sensors
class CameraConfig(_Strict):
    """Nadir pinhole camera: image size [px] and horizontal field of view [deg]."""

    width: Annotated[int, Field(ge=8, le=8192)] = 640
    height: Annotated[int, Field(ge=8, le=8192)] = 480
    hfov_deg: Annotated[float, Field(gt=1, lt=170)] = 100.0


class StereoNoiseConfig(_Strict):
    """Disparity noise model: sigma_z = z² · disparity_sigma_px / (f · baseline)."""

    disparity_sigma_px: NonNegative = 0.25
    baseline: Positive = 4.8


Rect = tuple[float, float, float, float]  # xmin, ymin, xmax, ymax [m]
XYZ = tuple[float, float, float]


class RenderConfig(_Strict):
    """Camera images rendered from the terrain (stereo mode): a multi-octave albedo of RMS
    relative contrast `albedo_contrast`, Lambert shading by a sun at `sun_azimuth_deg`
    (0 = +x, 90 = +y) and `sun_elevation_deg`, `ambient` light; optional shot noise (a pixel
    at white collects `full_well_e` electrons) and Gaussian blur `blur_sigma_px` [px].
    `poor_texture` regions have their albedo contrast scaled by `poor_texture_factor`.
    Exposure is fixed: intensity = albedo · shading, 1 = white (255); `albedo_mean` is the
    mean albedo. The albedo holds `texture_octaves` octaves of noise, wavelengths
    `texture_min_wavelength_m` · 2^k [m], seeded by `texture_seed`."""

    albedo_mean: Annotated[float, Field(gt=0, le=1)] = 0.6
    albedo_contrast: Annotated[float, Field(ge=0, le=1)] = 0.35
    texture_min_wavelength_m: Positive = 0.02
    texture_octaves: Annotated[int, Field(ge=1, le=16)] = 11
    sun_azimuth_deg: float = 135.0
    sun_elevation_deg: Annotated[float, Field(gt=0, le=90)] = 40.0
    ambient: Annotated[float, Field(ge=0, le=1)] = 0.25
    shot_noise: bool = False
    full_well_e: Positive = 4000.0
    blur_sigma_px: NonNegative = 0.0
    poor_texture: list[Rect] = []
    poor_texture_factor: Annotated[float, Field(ge=0, le=1)] = 0.03
    texture_seed: int = 0


class ImuConfig(_Strict):
    """Accelerometer and gyro at `rate_hz`: white noise densities and bias random walks
    (continuous time), initial bias spread (1 sigma). Defaults: the ADIS16448 MEMS IMU as
    described in the EuRoC MAV dataset's sensor file. Gravity: Mars, 3.721 m/s²."""

    rate_hz: Annotated[float, Field(ge=20, le=2000)] = 200.0
    accel_noise_density: NonNegative = 2.0e-3   # m/s²/√Hz
    gyro_noise_density: NonNegative = 1.6968e-4  # rad/s/√Hz
    accel_bias_rw: NonNegative = 3.0e-3         # m/s³/√Hz
    gyro_bias_rw: NonNegative = 1.9393e-5        # rad/s²/√Hz
    accel_bias_sigma: NonNegative = 0.02         # m/s²
    gyro_bias_sigma: NonNegative = 5.0e-4        # rad/s
    gravity: Positive = 3.721                    # m/s²


class LrfConfig(_Strict):
    """Laser range finder, one reading per camera frame along `axis_body` (unit vector in
    the body frame, from the body origin): noise `sigma_m` [m], readings beyond
    `max_range_m` [m] or lost with probability `dropout` are missing (NaN)."""

    axis_body: XYZ = (0.0, 0.0, -1.0)
    sigma_m: NonNegative = 0.02
    max_range_m: Positive = 40.0
    dropout: Annotated[float, Field(ge=0, lt=1)] = 0.0

    @model_validator(mode="after")
    def _unit(self) -> "LrfConfig":
        n = sum(a * a for a in self.axis_body) ** 0.5
        if abs(n - 1.0) > 1e-3:
            raise ValueError(f"axis_body must be a unit vector (got norm {n:.4f})")
        return self


class TrackerConfig(_Strict):
    """KLT feature tracker: up to `max_features` corners at least `min_distance_px` apart,
    pyramidal Lucas-Kanade (`window_px`, `pyramid_levels`), forward-backward check
    (`fb_max_px`), RANSAC on the fundamental matrix (`ransac_px`); replenished when fewer
    than `min_features` survive or a grid cell of the image is empty. The fundamental
    matrix is only fitted when at least `min_parallax_fraction` of the tracks leave the
    best homography (off-plane parallax); otherwise it is degenerate (flat ground, hover,
    pure rotation) and the homography's inliers are kept."""

    max_features: Annotated[int, Field(ge=8, le=2000)] = 150
    min_features: Annotated[int, Field(ge=4, le=2000)] = 100
    quality: Annotated[float, Field(gt=0, lt=1)] = 0.01
    min_distance_px: Positive = 20.0
    window_px: Annotated[int, Field(ge=5, le=63)] = 21
    pyramid_levels: Annotated[int, Field(ge=0, le=6)] = 3
    fb_max_px: Positive = 1.0
    ransac_px: Positive = 1.0
    grid: Annotated[int, Field(ge=1, le=16)] = 4
    min_parallax_fraction: Annotated[float, Field(gt=0, lt=1)] = 0.2

    @model_validator(mode="after")
    def _counts(self) -> "TrackerConfig":
        if self.min_features > self.max_features:
            raise ValueError(f"min_features ({self.min_features}) must be <= max_features"
                             f" ({self.max_features})")
        return self


class VioConfig(_Strict):
    """Range-VIO (gtsam fixed-lag smoother over IMU, feature and range-facet factors):
    `lag_s` [s] smoothing window, pixel noise `pixel_sigma_px`, LRF facet noise
    `range_sigma_m`; the estimate is `degraded` when fewer than `min_tracks` features are
    in use or a sensor gap exceeds `max_gap_s`. A new landmark starts on the ground plane
    at the laser point with a range prior of sigma `depth_prior_ratio` x its range; one
    whose reprojection error exceeds `outlier_px` is dropped; at most `max_landmarks`
    features are used per frame (new ones where the image has fewest). The facet's range
    sigma grows by `facet_curvature_per_m` x reach² (reach: farthest facet corner from the
    laser spot [m]), the miss of a plane on a curved terrain. Roll and pitch come from
    gravity over the first `init_frames` frames (the flight starts with a hover)."""

    lag_s: Positive = 2.0
    pixel_sigma_px: Positive = 1.0
    range_sigma_m: Positive = 0.05
    min_tracks: Annotated[int, Field(ge=3)] = 15
    max_gap_s: Positive = 0.25
    init_frames: Annotated[int, Field(ge=2, le=50)] = 5
    depth_prior_ratio: Positive = 0.3
    outlier_px: Positive = 3.0
    max_landmarks: Annotated[int, Field(ge=3)] = 80
    facet_curvature_per_m: NonNegative = 0.1


class KeyframeConfig(_Strict):
    """Keyframe buffer (paper Section 4): a new keyframe when the image overlap with the
    last keyframe, for a fronto-parallel plane at the LRF distance, falls below
    `max_overlap` (and never below `min_overlap`), with at least `min_tracked` features
    tracked in all keyframes of the window and the current image; `buffer` keyframes
    kept; bundle adjustment over the last `window` keyframes and the current image, with
    `max_iterations`; its landmarks drop observations reprojecting over `max_reproj_px`
    [px] and points seen under less than `min_parallax_deg` of parallax; each finite LRF
    range fixes the scale through the landmarks around the image centre with `lrf_sigma_m`
    [m] (sensor noise and the facet's misfit of the terrain). The adjustment runs every
    `refine_every` frames and whenever a keyframe joins the window; frames in between take
    their VIO pose with the last adjustment's correction."""

    min_overlap: Annotated[float, Field(gt=0, lt=1)] = 0.4
    max_overlap: Annotated[float, Field(gt=0, lt=1)] = 0.9
    min_tracked: Annotated[int, Field(ge=4)] = 20
    buffer: Annotated[int, Field(ge=2, le=100)] = 10
    window: Annotated[int, Field(ge=2, le=20)] = 4
    max_iterations: Annotated[int, Field(ge=1, le=100)] = 10
    refine_every: Annotated[int, Field(ge=1, le=100)] = 5
    max_reproj_px: Positive = 15.0
    min_parallax_deg: NonNegative = 1.0
    lrf_sigma_m: Positive = 0.05

    @model_validator(mode="after")
    def _order(self) -> "KeyframeConfig":
        if self.min_overlap >= self.max_overlap:
            raise ValueError(f"min_overlap ({self.min_overlap}) must be < max_overlap"
                             f" ({self.max_overlap})")
        if self.window > self.buffer:
            raise ValueError(f"window ({self.window}) must be <= buffer ({self.buffer})")
        return self


class StereoConfig(_Strict):
    """Dense stereo: a keyframe pairs with the current image when the baseline is between
    `min_baseline_ratio` and `max_baseline_ratio` of the height above ground and at most
    `max_baseline_tilt_deg` out of the current image plane (a climb or descent cannot be
    rectified); OpenCV semi-global matching with `num_disparities` (multiple of 16) and
    `block_size`; the range image keeps depths within `max_depth_m` [m] and drops pixels
    whose local image contrast (grey-level std over a block) is below `min_texture` (SGM
    fills texture-less areas with guesses). SGM's smoothness penalties are `p1` and `p2`
    times the block area: low, so that a rock a few pixels wide keeps its relief."""

    min_baseline_ratio: Positive = 0.1
    max_baseline_ratio: Positive = 0.5
    max_baseline_tilt_deg: Annotated[float, Field(gt=0, lt=90)] = 30.0
    num_disparities: Annotated[int, Field(ge=16, le=512, multiple_of=16)] = 96
    block_size: Annotated[int, Field(ge=1, le=21)] = 3
    uniqueness: Annotated[int, Field(ge=0, le=100)] = 10
    max_depth_m: Positive = 60.0
    min_texture: NonNegative = 1.5
    p1: Annotated[int, Field(ge=1)] = 4
    p2: Annotated[int, Field(ge=2)] = 16

    @model_validator(mode="after")
    def _penalties(self) -> "StereoConfig":
        if self.p2 <= self.p1:
            raise ValueError(f"p2 ({self.p2}) must be > p1 ({self.p1})")
        return self

    @model_validator(mode="after")
    def _ratios(self) -> "StereoConfig":
        if self.min_baseline_ratio >= self.max_baseline_ratio:
            raise ValueError(f"min_baseline_ratio ({self.min_baseline_ratio}) must be <"
                             f" max_baseline_ratio ({self.max_baseline_ratio})")
        return self


# --------------------------------------------------------------------------- map, detector
class MapConfig(_Strict):
    """Multi-resolution map: `layers` layers, finest cell `resolution` [m], `size` finest
    cells per side (each coarser layer halves the cell count and doubles the cell size)."""

    layers: Annotated[int, Field(ge=1, le=6)] = 3
    resolution: Positive = 0.06
    size: Annotated[int, Field(ge=8, le=8192)] = 512
    max_height_var: Positive = 1.0  # measurements noisier than this [m²] are rejected

    @model_validator(mode="after")
    def _divisible(self) -> "MapConfig":
        step = 2 ** (self.layers - 1)
        if self.size % step:
            raise ValueError(f"size ({self.size}) must be a multiple of 2**(layers-1) = {step}")
        return self


class DetectorConfig(_Strict):
    """Landing-site criteria (paper Section 6, defaults of Figure 10/11).

    safety_radius: radius of the safe landing area [m] (keep-out zone plus safety margin).
    keep_out_radius: radius the vehicle itself needs [m]; used by ground truth and scoring.
    slope_max_deg: maximum slope of the plane fitted over the safe landing area.
    rock_radius: radius of the rock area [m] in which height discontinuities are tested.
    roughness_max: maximum deviation from the local plane and maximum step in a rock area [m].
    min_confidence: minimum fraction of confidently observed cells in the safe landing area.
    max_cell_std: a cell counts as confidently observed when its std [m] is at most this.
    """

    safety_radius: Positive = 0.7
    keep_out_radius: Positive = 0.5
    slope_max_deg: Annotated[float, Field(gt=0, lt=90)] = 10.0
    rock_radius: Positive = 0.25
    roughness_max: Positive = 0.1
    min_confidence: Annotated[float, Field(ge=0, le=1)] = 0.9
    max_cell_std: Positive = 0.05
    early_exit: bool = True

    @model_validator(mode="after")
    def _radii(self) -> "DetectorConfig":
        if self.keep_out_radius > self.safety_radius:
            raise ValueError(
                f"keep_out_radius ({self.keep_out_radius}) must be <= safety_radius"
                f" ({self.safety_radius})"
            )
        return self


class QueryConfig(_Strict):
    """Query interface: a circle with less than `min_coverage` of its cells observed answers
    `insufficient_data`; `merge_distance` [m] merges remembered sites."""

    min_coverage: Annotated[float, Field(ge=0, le=1)] = 0.5
    merge_distance: Positive = 0.5


class PipelineConfig(_Strict):
    """How often the detector refreshes the remembered sites during a flight [s]."""

    detect_period: Positive = 2.0


# --------------------------------------------------------------------------- closed loop
class VehicleConfig(_Strict):
    """Kinematic vehicle and its battery: speeds [m/s], acceleration [m/s²], energy [Wh],
    power [W] in cruise (at `max_speed`) and hover; `reserve_fraction` of the battery is
    kept for an emergency landing."""

    max_speed: Positive = 2.0
    max_accel: Positive = 1.0
    climb_rate: Positive = 1.0
    descent_rate: Positive = 0.8
    battery_wh: Positive = 40.0
    cruise_w: Positive = 360.0
    hover_w: Positive = 320.0
    reserve_fraction: Annotated[float, Field(ge=0, lt=1)] = 0.2


class LandingConfig(_Strict):
    """Landing behaviour: target circle (`x`, `y`, `radius` [m]); survey lawnmower at
    `survey_height` [m] above terrain, lines overlapping by `overlap` of the swath; fallback
    search `fallback_radius` [m]; a chosen site is re-evaluated (circle `reevaluate_radius`)
    once the vehicle is within `reevaluate_distance` [m]; transit at `cruise_height` [m]."""

    x: float
    y: float
    radius: Positive = 3.0
    survey_height: Positive = 4.0
    overlap: Annotated[float, Field(ge=0, lt=1)] = 0.3
    fallback_radius: Positive = 30.0
    reevaluate_distance: Positive = 3.0
    reevaluate_radius: Positive = 1.0
    cruise_height: Positive = 5.0


class FaultConfig(_Strict):
    """A fault injected at `t_s` [s]: `battery_drop` loses `fraction` of the battery
    capacity at once; `emergency` is the operator's emergency-landing command. Sensor
    faults (stereo mode) last `duration_s` [s] (to the end when unset): `image_drop` and
    `lrf_dropout` lose `fraction` of the images / LRF readings, `imu_gap` loses all IMU
    samples."""

    t_s: NonNegative
    kind: Literal["battery_drop", "emergency", "image_drop", "imu_gap", "lrf_dropout"]
    fraction: Annotated[float, Field(gt=0, le=1)] | None = None
    duration_s: Positive | None = None

    @model_validator(mode="after")
    def _fraction(self) -> "FaultConfig":
        if self.kind in ("battery_drop", "image_drop", "lrf_dropout") and self.fraction is None:
            raise ValueError(f"kind '{self.kind}' needs 'fraction' (0, 1]")
        if self.kind == "imu_gap" and self.duration_s is None:
            raise ValueError("kind 'imu_gap' needs 'duration_s' > 0")
        return self

    def active(self, t_s: float) -> bool:
        """Whether a sensor fault covers time `t_s` [s]."""
        end = float("inf") if self.duration_s is None else self.t_s + self.duration_s
        return self.t_s <= t_s < end



# --------------------------------------------------------------------------- mission
class Mission(_Strict):
    """A whole mission: terrain, flight, sensors and every stage's configuration."""

    name: str = "mission"
    terrain: TerrainConfig
    flight: FlightConfig
    depth: Literal["simulated", "stereo"] = "simulated"
    camera: CameraConfig = CameraConfig()
    stereo_noise: StereoNoiseConfig = StereoNoiseConfig()
    render: RenderConfig = RenderConfig()
    imu: ImuConfig = ImuConfig()
    lrf: LrfConfig = LrfConfig()
    tracker: TrackerConfig = TrackerConfig()
    vio: VioConfig = VioConfig()
    keyframes: KeyframeConfig = KeyframeConfig()
    stereo: StereoConfig = StereoConfig()
    map: MapConfig = MapConfig()
    detector: DetectorConfig = DetectorConfig()
    query: QueryConfig = QueryConfig()
    pipeline: PipelineConfig = PipelineConfig()
    vehicle: VehicleConfig = VehicleConfig()
    landing: LandingConfig | None = None  # closed-loop landing (navcore.closed_loop)
    faults: list[FaultConfig] = []
    seed: int = 0
    base_dir: str = Field(default=".", exclude=True)

    @model_validator(mode="after")
    def _stereo_initialises(self) -> "Mission":
        """The VIO levels itself from gravity during its first frames: the vehicle must be
        still then, so a stereo flight starts with a hover at least that long."""
        needed = self.vio.init_frames / self.flight.frame_rate
        if self.depth == "stereo" and self.flight.hover_s < needed:
            raise ValueError(
                f"flight.hover_s ({self.flight.hover_s:g} s) must be >= vio.init_frames /"
                f" flight.frame_rate = {needed:g} s in stereo mode (the VIO levels itself"
                " from gravity while hovering)")
        return self

    def resolve(self, relative: str) -> Path:
        """A path from the mission file, resolved against the file's folder."""
        p = Path(relative)
        return p if p.is_absolute() else Path(self.base_dir) / p


def format_validation_error(err: ValidationError) -> list[str]:
    """One line per problem: `dotted.field.path: reason (got value)`."""
    lines = []
    for e in err.errors():
        loc = ".".join(str(p) for p in e["loc"]) or "<root>"
        msg = e["msg"].removeprefix("Value error, ")
        got = f" (got {e['input']!r})" if e["type"] != "missing" and "input" in e else ""
        if isinstance(e.get("input"), dict):
            got = ""
        lines.append(f"{loc}: {msg}{got}")
    return lines


def mission_from_dict(data: object, source: str = "<mission>", base_dir: str = ".") -> Mission:
    """Validate a mission mapping; raise `MissionError` naming each bad field."""
    if not isinstance(data, dict):
        raise MissionError(source, [f"<root>: expected a mapping (got {type(data).__name__})"])
    try:
        return Mission.model_validate({**data, "base_dir": base_dir})
    except ValidationError as err:
        raise MissionError(source, format_validation_error(err)) from None


def load_mission(path: str | Path) -> Mission:
    """Read and validate a mission YAML file."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as err:
        raise MissionError(str(path), [f"<file>: cannot read ({err.strerror})"]) from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise MissionError(str(path), [f"<yaml>: {err}"]) from None
    return mission_from_dict(data, str(path), str(path.parent))


def load_detector_config(path: str | Path) -> DetectorConfig:
    """A detector config from YAML: a mission's `detector` block or a bare detector mapping."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as err:
        raise MissionError(str(path), [f"<file>: {err}"]) from None
    if isinstance(data, dict) and "detector" in data:
        data = data["detector"]
    try:
        return DetectorConfig.model_validate(data or {})
    except ValidationError as err:
        problems = [f"detector.{p}" for p in format_validation_error(err)]
        raise MissionError(str(path), problems) from None

