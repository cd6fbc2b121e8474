"""Typed configs of the simulated world (group ``sim``) and its recording stages (``demos``, ``waving``).

Lengths in metres, angles in degrees, times in seconds. Defaults are the tiny preset; ``conf/sim/default.yaml``,
``conf/demos/default.yaml`` and ``conf/waving/default.yaml`` mirror them field by field. Each task's own
config lives next to the task (``motionfield/sim/tasks/<task>.py``) and is nested here under ``sim.tasks``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from motionfield.config import check, register_group
from motionfield.sim.tasks.insert import InsertConfig
from motionfield.sim.tasks.push import PushConfig
from motionfield.sim.tasks.rotate import RotateConfig
from motionfield.sim.tasks.track import TrackConfig
from motionfield.sim.tasks.wrench import WrenchConfig

AGENTS = ("hand", "robot")
RGB_CODECS = ("mp4", "png")


def _pair(key: str, v: list[float], lo: float = 0.0) -> None:
    check(len(v) == 2 and lo <= v[0] <= v[1], key, v, f"must be a [low, high] pair with {lo} <= low <= high")


@dataclass
class CameraConfig:
    """The fixed RGBD camera (D435-like colour intrinsics at 4:3; the stereo baseline is in ``sensor``).

    Attributes:
        width, height: render resolution (pixels, 4:3).
        fovy_deg: vertical field of view (D435 colour at 640x480: ~42.5 deg, fx ~ 615 px).
        look_at: point of the work area the camera looks at (base frame, m).
        distance_m: camera distance from ``look_at`` (the paper: object 40-50 cm from the camera).
        elevation_deg: camera height angle above the table plane.
        azimuth_deg: horizontal direction from ``look_at`` to the camera, from +x counter-clockwise (0: the
            camera faces the robot base from across the table).
    """

    width: int = 160
    height: int = 120
    fovy_deg: float = 42.5
    look_at: list[float] = field(default_factory=lambda: [0.5, 0.0, 0.02])
    distance_m: float = 0.45
    elevation_deg: float = 55.0
    azimuth_deg: float = 0.0

    def __post_init__(self) -> None:
        check(16 <= self.width <= 4096 and 16 <= self.height <= 4096, "sim.camera.width/height",
              (self.width, self.height), "must be in [16, 4096]")
        check(10.0 < self.fovy_deg < 120.0, "sim.camera.fovy_deg", self.fovy_deg, "must be in (10, 120)")
        check(len(self.look_at) == 3, "sim.camera.look_at", self.look_at, "must be [x, y, z]")
        check(0.15 <= self.distance_m <= 2.0, "sim.camera.distance_m", self.distance_m, "must be in [0.15, 2]")
        check(5.0 <= self.elevation_deg <= 89.0, "sim.camera.elevation_deg", self.elevation_deg,
              "must be in [5, 89]")


@dataclass
class SensorConfig:
    """Realistic stereo depth (see ``motionfield.sim.sensor``); defaults of the order of a D435 at 0.5 m.

    Attributes:
        enabled: False = oracle view (sensor depth equals the clean depth).
        strength: multiplies every random effect (noise std, flying/dropout probabilities).
        stereo_shadows: holes where the second imager cannot see the surface.
        baseline_m: stereo baseline (D435: 50 mm).
        native_width: width of the native stereo image; pixel-sized parameters below are in its pixels.
        stereo_focal_px: focal length of the stereo imagers in native pixels (D435 at 640x480: ~383).
        disparity_noise_px / disparity_corr_noise_px: white / spatially correlated disparity noise std (px).
        noise_corr_px: correlation length of the correlated component (native px).
        depth_unit_m: quantisation step (D435: 1 mm).
        min_depth_m / max_depth_m: working range; outside reads 0.
        edge_threshold_m: depth jump within a 3x3 neighbourhood that makes a pixel an edge pixel.
        flying_prob: probability that an edge pixel reads a value between foreground and background.
        edge_dropout_prob: probability that an edge pixel reads 0.
        dropout_base: fraction of pixels lost in clumps on a static scene.
        dropout_motion: extra fraction lost at strong motion blur (saturating).
        dropout_blob_px: clump size (native px).
        blur_scale_px: motion blur (native px per exposure) at which the extra loss reaches 63% of its max.
        exposure_s: exposure time used for the blur length.
    """

    enabled: bool = True
    strength: float = 1.0
    stereo_shadows: bool = True
    baseline_m: float = 0.05
    native_width: int = 640
    stereo_focal_px: float = 383.0
    disparity_noise_px: float = 0.05
    disparity_corr_noise_px: float = 0.08
    noise_corr_px: float = 12.0
    depth_unit_m: float = 0.001
    min_depth_m: float = 0.1
    max_depth_m: float = 3.0
    edge_threshold_m: float = 0.01
    flying_prob: float = 0.04
    edge_dropout_prob: float = 0.25
    dropout_base: float = 0.07
    dropout_motion: float = 0.5
    dropout_blob_px: float = 5.0
    blur_scale_px: float = 8.0
    exposure_s: float = 0.01

    def __post_init__(self) -> None:
        check(self.strength >= 0.0, "sim.sensor.strength", self.strength, "must be >= 0")
        check(0.0 < self.baseline_m < 0.5, "sim.sensor.baseline_m", self.baseline_m, "must be in (0, 0.5)")
        check(self.native_width > 0, "sim.sensor.native_width", self.native_width, "must be > 0")
        check(self.stereo_focal_px > 0, "sim.sensor.stereo_focal_px", self.stereo_focal_px, "must be > 0")
        for k in ("disparity_noise_px", "disparity_corr_noise_px", "noise_corr_px", "depth_unit_m",
                  "dropout_blob_px", "exposure_s", "edge_threshold_m"):
            check(getattr(self, k) >= 0.0, f"sim.sensor.{k}", getattr(self, k), "must be >= 0")
        for k in ("flying_prob", "edge_dropout_prob", "dropout_base", "dropout_motion"):
            check(0.0 <= getattr(self, k) <= 1.0, f"sim.sensor.{k}", getattr(self, k), "must be in [0, 1]")
        check(self.blur_scale_px > 0, "sim.sensor.blur_scale_px", self.blur_scale_px, "must be > 0")
        check(0.0 <= self.min_depth_m < self.max_depth_m, "sim.sensor.min_depth_m/max_depth_m",
              (self.min_depth_m, self.max_depth_m), "must satisfy 0 <= min < max")


@dataclass
class HandConfig:
    """The human demonstrator's motion.

    Attributes:
        speed: global speed factor (2 = every demo twice as fast; 1 = 3-6 s demos as in the paper).
        speed_jitter: per-episode speed factor log-uniform in [1/(1+j), 1+j].
        segment_jitter: per-segment speed factor uniform in [1-j, 1+j].
        time_warp: max amplitude (< 1) of the within-segment time warp (lopsided speed profiles).
        pause_s: [low, high] pause between segments.
        via_offset_m: max sideways bulge of free-space straight moves.
        tremor_freq_hz / tremor_bandwidth_hz: physiological tremor band (~7 Hz).
        tremor_peak_acc: peak translational tremor acceleration (m/s^2; ~10 cm/s^2 as the authors observed).
        tremor_peak_ang_acc: peak rotational tremor acceleration (rad/s^2).
        correction_prob: the chance that the demonstrator misses the end of an aimed move (a task's final
            alignment, ``Move.aim``) and corrects: it first reaches a pose off by ``correction_offset_m``
            ([low, high], horizontally, in a random direction) and up to ``correction_yaw_deg`` about the vertical,
            holds it for 0.1 s + U[pause_s] (seeing the miss), then moves to the true end in ``correction_s``
            (nominal, divided by the speed factors). Demonstrations only: the robot's reference path has no misses.
            0 = never (the default). Only moves a task marks as aimed are missed (today insert's alignment).
    """

    speed: float = 1.25
    speed_jitter: float = 0.25
    segment_jitter: float = 0.15
    time_warp: float = 0.3
    pause_s: list[float] = field(default_factory=lambda: [0.0, 0.2])
    via_offset_m: float = 0.015
    tremor_freq_hz: float = 7.0
    tremor_bandwidth_hz: float = 1.0
    tremor_peak_acc: float = 0.10
    tremor_peak_ang_acc: float = 1.0
    correction_prob: float = 0.0
    correction_offset_m: list[float] = field(default_factory=lambda: [0.003, 0.01])
    correction_yaw_deg: float = 6.0
    correction_s: float = 0.4

    def __post_init__(self) -> None:
        check(0.05 <= self.speed <= 20.0, "sim.hand.speed", self.speed, "must be in [0.05, 20]")
        check(0.0 <= self.speed_jitter <= 2.0, "sim.hand.speed_jitter", self.speed_jitter, "must be in [0, 2]")
        check(0.0 <= self.segment_jitter < 0.9, "sim.hand.segment_jitter", self.segment_jitter,
              "must be in [0, 0.9)")
        check(0.0 <= self.time_warp < 1.0, "sim.hand.time_warp", self.time_warp, "must be in [0, 1)")
        _pair("sim.hand.pause_s", self.pause_s)
        check(self.via_offset_m >= 0.0, "sim.hand.via_offset_m", self.via_offset_m, "must be >= 0")
        check(self.tremor_freq_hz > 0.0, "sim.hand.tremor_freq_hz", self.tremor_freq_hz, "must be > 0")
        check(0.0 <= self.tremor_bandwidth_hz < self.tremor_freq_hz, "sim.hand.tremor_bandwidth_hz",
              self.tremor_bandwidth_hz, "must be in [0, tremor_freq_hz)")
        check(self.tremor_peak_acc >= 0.0 and self.tremor_peak_ang_acc >= 0.0, "sim.hand.tremor_peak_acc",
              (self.tremor_peak_acc, self.tremor_peak_ang_acc), "must be >= 0")
        check(0.0 <= self.correction_prob <= 1.0, "sim.hand.correction_prob", self.correction_prob,
              "must be in [0, 1]")
        _pair("sim.hand.correction_offset_m", self.correction_offset_m)
        check(0.0 <= self.correction_yaw_deg <= 45.0 and self.correction_s > 0.0,
              "sim.hand.correction_yaw_deg/correction_s", (self.correction_yaw_deg, self.correction_s),
              "must be in [0, 45] deg / > 0 s")


@dataclass
class RobotConfig:
    """The robot's motion limits.

    Attributes:
        max_speed_mps / max_angular_speed_dps: fastest gripper motion; a control step asking for more is
            shortened along the same screw (xArm7-like Cartesian speed limit; the angular one leaves room for
            the demonstrated wrench turn).
    """

    max_speed_mps: float = 1.0
    max_angular_speed_dps: float = 600.0

    def __post_init__(self) -> None:
        check(self.max_speed_mps > 0, "sim.robot.max_speed_mps", self.max_speed_mps, "must be > 0")
        check(self.max_angular_speed_dps > 0, "sim.robot.max_angular_speed_dps", self.max_angular_speed_dps,
              "must be > 0")


@dataclass
class PhysicsConfig:
    """Attributes:
        timestep: physics step (s).
        weld_timeconst: time constant of the weld holding the holder at its mocap target (s, >= 2 timesteps).
        contact_timeconst: time constant of every contact (s, >= 2 timesteps, well below weld_timeconst so
            that contacts win against the weld).
        holder_mass: mass of the hand / gripper body (kg; gravity compensated).
        noslip_iterations: MuJoCo noslip solver iterations (0 = off).
    """

    timestep: float = 0.002
    weld_timeconst: float = 0.01
    contact_timeconst: float = 0.004
    holder_mass: float = 0.6
    noslip_iterations: int = 0

    def __post_init__(self) -> None:
        check(0 < self.timestep <= 0.01, "sim.physics.timestep", self.timestep, "must be in (0, 0.01]")
        check(self.weld_timeconst >= 2 * self.timestep, "sim.physics.weld_timeconst", self.weld_timeconst,
              "must be >= 2 * timestep")
        check(2 * self.timestep <= self.contact_timeconst < self.weld_timeconst, "sim.physics.contact_timeconst",
              self.contact_timeconst, "must be in [2 * timestep, weld_timeconst)")
        check(self.holder_mass > 0, "sim.physics.holder_mass", self.holder_mass, "must be > 0")
        check(self.noslip_iterations >= 0, "sim.physics.noslip_iterations", self.noslip_iterations, "must be >= 0")


@dataclass
class TasksConfig:
    """One config per registered task (``motionfield.sim.tasks``)."""

    rotate: RotateConfig = field(default_factory=RotateConfig)
    track: TrackConfig = field(default_factory=TrackConfig)
    push: PushConfig = field(default_factory=PushConfig)
    wrench: WrenchConfig = field(default_factory=WrenchConfig)
    insert: InsertConfig = field(default_factory=InsertConfig)


@dataclass
class SimConfig:
    """The simulated world.

    Attributes:
        fps: camera frame rate = control rate of ``step_to`` (Hz).
        shadows: render shadows in RGB (slow on CPU; off by default).
        msaa_samples: multisample anti-aliasing of the RGB image (0 = off; costs ~2x per RGB pass on CPU).
        round_slices: polygon slices of round primitives (MuJoCo ``numslices``; stacks = half of it); fewer
            render faster on the CPU (12: ~2x faster than MuJoCo's 28), more look smoother at high resolution.
        distractors: number of static distractor objects placed on the table per episode (0 = none).
        appearance_seed: seed of textures and colours (a new value = a new look of table, objects, skin).
        layout_yaw_deg: [low, high] of every absolute yaw a task layout draws (world frame, about +z: the held
            object's start, the rotate pad, the push and cable headings, the wrench approach (from the nut's far
            side), the insert slot); the yaw *changes* a task asks for keep their own ranges. [-180, 180] = any
            orientation (the paper preset); the tiny default +-30 deg is what its 12 demos per task cover (README,
            Policy).
    """

    fps: float = 15.0
    shadows: bool = False
    msaa_samples: int = 0
    round_slices: int = 12
    distractors: int = 0
    appearance_seed: int = 0
    layout_yaw_deg: list[float] = field(default_factory=lambda: [-30.0, 30.0])
    camera: CameraConfig = field(default_factory=CameraConfig)
    sensor: SensorConfig = field(default_factory=SensorConfig)
    hand: HandConfig = field(default_factory=HandConfig)
    robot: RobotConfig = field(default_factory=RobotConfig)
    physics: PhysicsConfig = field(default_factory=PhysicsConfig)
    tasks: TasksConfig = field(default_factory=TasksConfig)

    def __post_init__(self) -> None:
        check(1.0 <= self.fps <= 240.0, "sim.fps", self.fps, "must be in [1, 240]")
        check(1.0 / self.fps >= 2 * self.physics.timestep, "sim.fps", self.fps,
              f"a frame must span >= 2 physics steps of {self.physics.timestep} s")
        check(self.msaa_samples in (0, 2, 4, 8), "sim.msaa_samples", self.msaa_samples, "must be 0, 2, 4 or 8")
        check(6 <= self.round_slices <= 64, "sim.round_slices", self.round_slices, "must be in [6, 64]")
        check(0 <= self.distractors <= 16, "sim.distractors", self.distractors, "must be in [0, 16]")
        check(self.appearance_seed >= 0, "sim.appearance_seed", self.appearance_seed, "must be >= 0")
        check(len(self.layout_yaw_deg) == 2 and -180.0 <= self.layout_yaw_deg[0] <= self.layout_yaw_deg[1] <= 180.0,
              "sim.layout_yaw_deg", self.layout_yaw_deg, "must be [low, high] within [-180, 180]")


@dataclass
class DemosConfig:
    """Stage ``record_demos``: human-hand demonstrations of one task (DVC runs it once per task).

    Attributes:
        task: registered task name (``motionfield.sim.tasks.TASKS``).
        num_demos: demos per task name (paper Table 4: 80 / 80 / 80 / 80 / 125).
        out_dir: output root; videos go to ``<out_dir>/<task>/<task>_<index>/`` plus ``manifest.json``.
        max_retries: failed demos (by the task's success check) retried with the next seed, at most this many
            times in total per task; more failures fail the stage.
        rgb_codec: ``mp4`` or ``png`` frames.
        log_videos: number of demos logged to MLflow as mp4 (rgb | sensor depth | clean depth).
    """

    task: str = "rotate"
    num_demos: dict[str, int] = field(default_factory=lambda: {
        "rotate": 12, "track": 12, "push": 12, "wrench": 12, "insert": 12})
    out_dir: str = "data/demos"
    max_retries: int = 10
    rgb_codec: str = "mp4"
    log_videos: int = 1

    def __post_init__(self) -> None:
        from motionfield.sim.tasks import TASKS

        check(self.task in TASKS, "demos.task", self.task, f"must be one of {sorted(TASKS)}")
        for k, v in self.num_demos.items():
            check(k in TASKS, f"demos.num_demos.{k}", v, f"unknown task (known: {sorted(TASKS)})")
            check(v >= 1, f"demos.num_demos.{k}", v, "must be >= 1")
        check(self.task in self.num_demos, "demos.num_demos", dict(self.num_demos), f"has no entry for {self.task}")
        check(bool(self.out_dir), "demos.out_dir", self.out_dir, "must be a path")
        check(self.max_retries >= 0, "demos.max_retries", self.max_retries, "must be >= 0")
        check(self.rgb_codec in RGB_CODECS, "demos.rgb_codec", self.rgb_codec, f"must be one of {RGB_CODECS}")
        check(self.log_videos >= 0, "demos.log_videos", self.log_videos, "must be >= 0")


@dataclass
class WavingConfig:
    """Stage ``record_waving``: the robot gripper waves random objects in front of the camera (paper sec. 5.1).

    Attributes:
        num_videos: number of videos.
        duration_s: length of each video.
        shapes: primitive shape families to draw from (``motionfield.sim.waving.SHAPES``).
        mesh_dirs: repo-relative folders of meshes (OBJ/STL/PLY/GLB/OFF) of unseen shapes, drawn with
            probability ``mesh_prob`` when given.
        mesh_prob: probability of a mesh object when ``mesh_dirs`` is non-empty.
        size_m: [low, high] largest dimension of an object.
        distance_m: [low, high] distance of the motion's waypoints from the camera.
        speed_mps: [low, high] mean translational speed of a move (log-uniform: slow and fast moves).
        rot_speed_dps: [low, high] mean rotational speed of a move (deg/s, log-uniform).
        max_tilt_deg: largest angle between the gripper's approach axis and its mean direction.
        out_dir: output folder (one project-format video per wave + manifest.json).
        rgb_codec: ``mp4`` or ``png``.
        log_videos: number of videos logged to MLflow.
    """

    num_videos: int = 32
    duration_s: float = 3.0
    shapes: list[str] = field(default_factory=lambda: ["box", "cylinder", "capsule", "ellipsoid", "sphere",
                                                       "composite"])
    mesh_dirs: list[str] = field(default_factory=list)
    mesh_prob: float = 0.5
    size_m: list[float] = field(default_factory=lambda: [0.05, 0.15])
    distance_m: list[float] = field(default_factory=lambda: [0.28, 0.42])
    speed_mps: list[float] = field(default_factory=lambda: [0.03, 0.3])
    rot_speed_dps: list[float] = field(default_factory=lambda: [10.0, 120.0])
    max_tilt_deg: float = 50.0
    out_dir: str = "data/waving"
    rgb_codec: str = "mp4"
    log_videos: int = 1

    def __post_init__(self) -> None:
        from motionfield.sim.waving import SHAPES

        check(self.num_videos >= 1, "waving.num_videos", self.num_videos, "must be >= 1")
        check(self.duration_s > 0, "waving.duration_s", self.duration_s, "must be > 0")
        check(len(self.shapes) > 0, "waving.shapes", self.shapes, "must name at least one shape")
        for s in self.shapes:
            check(s in SHAPES, "waving.shapes", s, f"unknown shape (known: {sorted(SHAPES)})")
        check(0.0 <= self.mesh_prob <= 1.0, "waving.mesh_prob", self.mesh_prob, "must be in [0, 1]")
        _pair("waving.size_m", self.size_m, 0.01)
        _pair("waving.distance_m", self.distance_m, 0.15)
        _pair("waving.speed_mps", self.speed_mps, 1e-4)
        _pair("waving.rot_speed_dps", self.rot_speed_dps, 1e-3)
        check(0.0 <= self.max_tilt_deg <= 90.0, "waving.max_tilt_deg", self.max_tilt_deg, "must be in [0, 90]")
        check(bool(self.out_dir), "waving.out_dir", self.out_dir, "must be a path")
        check(self.rgb_codec in RGB_CODECS, "waving.rgb_codec", self.rgb_codec, f"must be one of {RGB_CODECS}")
        check(self.log_videos >= 0, "waving.log_videos", self.log_videos, "must be >= 0")


register_group("sim", SimConfig)
register_group("demos", DemosConfig)
register_group("waving", WavingConfig)
