"""The servo environment: one task config's scene, features, goal, reward and termination.

:class:`ServoEnv` wraps the dm_control environment of the scene (the physics task in
``vsrl.sim.task`` moves the camera and renders) and adds what makes it a servo task:

* the feature pipeline (``vsrl.vision.pipeline``): image -> measured pixels, visibility,
  estimated depths, with the configured noise and depth errors;
* the goal: s* and Z* measured in the image rendered at the desired pose (the paper's
  prerecorded target image), the NN-RL grid and the areas of interest around s*;
* the per-step reward: Eq 18 on the tracked feature's cell, towards area 1, and the error
  norm |s - s*| (Eq 1) of every observation;
* termination, decided here alone (:class:`ServoStep`'s ``status``).

``reset(seed=...)`` seeds the environment's randomness (the pixel noise and the dm_control
task's generator) from child 0 of ``SeedSequence(seed)``; controllers draw from child 1. With a
start distribution (``[start] distribution``, docs/starts.md) each reset draws the episode's
start from child 4 (:attr:`ServoEnv.start_pose`).
``step(twist)`` applies a camera twist (optical frame, m/s and rad/s) for one control period.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vsrl.servo import registry as controllers
from vsrl.servo.config import ConfigError, TaskConfig
from vsrl.control import Area, Grid, ServoObservation, error_norm
from vsrl.control.reward import reward as eq18_reward
from vsrl.sim import poses
from vsrl.sim.lighting import Lighting, LightingState
from vsrl.sim.occluder import Occluder
from vsrl.sim.plants import PlantError
from vsrl.sim.scene_geometry import SceneGeometry, scene_geometry
from vsrl.sim.start_distribution import StartError, draw_valid
from vsrl.sim.status import Status
from vsrl.sim.task import SceneConfig, make_environment
from vsrl.vision import DepthEstimator, ExactFeatures, PixelNoise, PointTracker, transform_points
from vsrl.vision.calibration_files import read_calibration
from vsrl.vision.lens import CameraSettings, DistortionMaps
from vsrl.vision.pipeline import FeaturePipeline

RUNNING = "running"
CONVERGED = "converged"
TARGET_LOST = "target_lost"
MAX_ITERATIONS = "max_iterations"
STALE_MEASUREMENTS = "stale_measurements"
#: Statuses of the plant's step (``vsrl.sim.status.Status``): the observation that follows is
#: not given to the controller (after physics_error it is MuJoCo's reset state).
PLANT_FAULTS = tuple(s.label for s in Status if s != Status.OK)


@dataclass(frozen=True)
class ServoStep:
    """One observation of the servo, and whether the episode ends with it.

    Attributes:
        features: what a controller sees (``ServoObservation``; ``converged`` set).
        image: the wrist camera's image (H, W[, 3]) uint8 (black if the task renders none).
        camera_pose: oMc (4, 4), the optical frame in the paper's world frame o.
        joint_positions, joint_velocities: (nq,) [rad, rad/s]; empty for the free camera.
        error_norm: |s - s*| [px] over all points, NaN unless every point is visible.
        reward: Eq 18 for the tracked feature's move over the last step towards area 1
            (+100 inside, +30 closer, -30 farther, 0 same); NaN at reset or while the
            tracked feature is not visible in either observation.
        iteration: 1 for the reset observation, k + 1 after k steps.
        status: "running"; or why the episode ends here: "converged" (every point visible,
            error norm under controller.tolerance_px), "target_lost" (no feature visible for
            controller.lost_target_iterations observations in a row), "stale_measurements" (no
            fresh measurement for controller.lost_target_iterations: every frame dropped),
            "max_iterations" (the
            budget of controller.max_iterations control iterations is spent), or a plant
            fault (``PLANT_FAULTS``: singularity_halt, joint_limit_halt, invalid_command,
            physics_error).
    """

    features: ServoObservation
    image: np.ndarray
    camera_pose: np.ndarray
    joint_positions: np.ndarray
    joint_velocities: np.ndarray
    error_norm: float
    reward: float
    iteration: int
    status: str = RUNNING

    @property
    def last(self) -> bool:
        """The episode ends with this observation."""
        return self.status != RUNNING

    @property
    def actionable(self) -> bool:
        """A controller computes on it (and it is a trajectory row): every observation but
        those after a plant fault or past the budget."""
        return self.status not in PLANT_FAULTS and self.status != MAX_ITERATIONS


def scene_config(cfg: TaskConfig, source: str = "<config>",
                 camera: CameraSettings | None = None) -> SceneConfig:
    camera = camera_settings(cfg, source) if camera is None else camera
    intrinsics = camera.intrinsics
    explicit = (intrinsics.fu, intrinsics.fv, intrinsics.u0, intrinsics.v0) if camera.explicit else None
    occluder = cfg.occluder.shape if cfg.occluder.enabled else None
    scene = {f.name: getattr(cfg.scene, f.name) for f in dataclasses.fields(cfg.scene)}
    scene.update(model_file=_model_file(cfg, source), intrinsics_px=explicit, occluder=occluder,
                 start_xyz_o=cfg.start.position, start_rpy_deg=cfg.start.rpy_deg)
    return SceneConfig(**scene)


def camera_settings(cfg: TaskConfig, source: str = "<config>") -> CameraSettings:
    """The true camera: the [camera] keys, or its calibration file (resolved like
    scene.model_file), whose image size must be the scene's."""
    cam = cfg.camera
    if not cam.calibration_file:
        return cam.build(cfg.scene)
    key = "camera.calibration_file"
    if cam.fx is not None or any(cam.distortion):
        raise ConfigError("give either a calibration file or camera.fx/fy/cx/cy and "
                          "camera.distortion, not both", source, key, cam.calibration_file)
    path = _resolve(cam.calibration_file, source, key)
    try:
        # Any problem of the file (format, keys, sizes, numbers, another image size) is a
        # CalibrationFileError naming the file: bad input, exit 2.
        cal = read_calibration(path, image_size=(cfg.scene.width, cfg.scene.height))
    except ValueError as err:
        raise ConfigError(str(err), source, key, cam.calibration_file) from None
    K, lens = cal.intrinsics, cal.distortion
    try:
        return CameraSettings(width=K.width, height=K.height, fovy_deg=cfg.scene.fovy_deg, fx=K.fu,
                              fy=K.fv, cx=K.u0, cy=K.v0, distortion=tuple(lens.coefficients.tolist()))
    except ValueError as err:
        raise ConfigError(f"{path}: {err}", source, key, cam.calibration_file) from None


def _model_file(cfg: TaskConfig, source: str) -> str:
    """Resolve scene.model_file against the task file's folder, then the repository."""
    name = cfg.scene.model_file
    return _resolve(name, source, "scene.model_file") if name else ""


def _resolve(name: str, source: str, key: str) -> str:
    """A file named in a task: absolute, or relative to the task file's folder, the repository
    or the working directory (in that order)."""
    from vsrl.sim.assets import MODELS_DIR

    candidates = [Path(name)]
    if not Path(name).is_absolute():
        candidates = [Path(source).parent / name, MODELS_DIR.parent / name, Path.cwd() / name]
    for path in candidates:
        if path.is_file():
            return str(path.resolve())
    raise ConfigError("file not found", source, key, name)


#: The keys of a task that name files: (section, key). controller.policy is resolved by
#: vsrl.rl.policy_controller in the same places but the working directory.
FILE_KEYS = (("scene", "model_file"), ("camera", "calibration_file"), ("controller", "policy"))


def absolute_paths(cfg: TaskConfig, source: str) -> TaskConfig:
    """``cfg`` with each relative file key (:data:`FILE_KEYS`) replaced by the absolute path it
    resolves to from the task file ``source`` (:func:`_resolve`), so that a copy of the config
    written elsewhere (the run folder's config.toml) names the same files from any working
    directory. A name that resolves to no file stays as given: building the episode reports it."""
    changes = {}
    for section, key in FILE_KEYS:
        table = getattr(cfg, section)
        name = getattr(table, key)
        if not name or Path(name).is_absolute():
            continue
        try:
            path = _resolve(name, source, f"{section}.{key}")
        except ConfigError:
            continue
        changes[section] = (table.model_copy(update={key: path}) if hasattr(table, "model_copy")
                            else dataclasses.replace(table, **{key: path}))
    return cfg.model_copy(update=changes) if changes else cfg


class ServoEnv:
    """The servo task of one validated config (see the module docstring).

    Building it compiles the scene, renders the desired image and measures s* from it; it
    raises ConfigError for a config the scene cannot satisfy (image larger than the
    off-screen buffer, desired pose that does not see every point, areas leaving the grid for
    a two-step controller, see :meth:`check_areas`),
    AssetError for a model that does not load and PlantError for an unreachable start.
    """

    def __init__(self, cfg: TaskConfig, source: str = "<config>"):
        self.config, self.source = cfg, source
        #: The true camera (intrinsics and lens), from the [camera] keys or a calibration file.
        self.camera = camera_settings(cfg, source)
        self._env = make_environment(scene_config(cfg, source, self.camera), seed=cfg.run.seed)
        physics = self._env.physics
        max_w, max_h = int(physics.model.vis.global_.offwidth), int(physics.model.vis.global_.offheight)
        if cfg.scene.width > max_w or cfg.scene.height > max_h:
            raise ConfigError(f"image size exceeds the renderer's off-screen buffer {max_w} x {max_h}",
                              source, "scene.width x scene.height",
                              f"{cfg.scene.width} x {cfg.scene.height}")
        self.intrinsics = self.camera.intrinsics
        #: The camera model the controller believes (Section 6.2.1's calibration error).
        self.intrinsics_ctrl = self.intrinsics.with_errors(*cfg.disturbances.calibration)
        lens = self.camera.lens
        #: The lens of the true camera (None: an ideal pinhole), applied to every render once
        #: through maps computed here; the controller undistorts with it when it knows it.
        self.lens = None if lens.is_identity else lens
        self._lens_maps = DistortionMaps(self.intrinsics, lens) if self.lens else None
        wMo = physics.paper_world_pose()
        points_o = transform_points(poses.inverse(wMo), physics.target_points_w())
        f = cfg.features
        self.features = FeaturePipeline(
            source=f.source, intrinsics=self.intrinsics, intrinsics_ctrl=self.intrinsics_ctrl,
            points_o=points_o, tracker=PointTracker(points_o[:, :2], gate_px=f.gate_px),
            exact=ExactFeatures(points_o, self.intrinsics),
            noise=PixelNoise(cfg.disturbances.noise_sigma_px, self._stream(cfg.run.seed, 0)),
            depth=DepthEstimator.from_settings(cfg.depth),
            threshold=f.threshold_level, min_area=f.min_area_px,
            max_area=f.max_area_px,
            filter_iterations=f.filter_iterations, lens=self.lens,
            lens_ctrl=self.lens if cfg.camera.controller_distortion == "known" else None)
        if cfg.scene.tag is not None:
            # The "apriltag" target: its rendered features are the tag's corners (docs/tag.md).
            from vsrl.vision.tag import PNP_METHOD, TagDetector

            self.features.tag = TagDetector(*cfg.scene.tag)
            self.features.depth.pnp_method = PNP_METHOD  # PnP depths from the square (IPPE)
        self._measure_goal()
        # Exact features need no pixels: render only if something will show the images.
        self.task.render_images = f.source == "pixels" or cfg.run.rerun != "off"
        self._make_areas()
        #: The iteration budget (``controller.max_iterations``; a benchmark may lower it).
        self.max_iterations = cfg.controller.max_iterations
        self._last: ServoStep | None = None
        self._lost_for = 0
        # Latency and dropped frames (features.latency_iterations, drop_probability): the
        # measurements of the last latency + 1 iterations (None for a lost frame), oldest first.
        self._drop_rng = self._stream(cfg.run.seed, 2)
        self._delay: deque = deque(maxlen=f.latency_iterations + 1)
        self._delivered: tuple | None = None
        self._stale_for = 0
        # Changing light (lighting.*).
        self.lighting = Lighting(physics)
        #: The occluder crossing the view (occluder.*), or None.
        self.occluder = Occluder(physics, cfg.occluder, wMo) if cfg.occluder.enabled else None
        if self.occluder is not None:
            self._points_w = physics.target_points_w()  # the target does not move
            self.features.occluded = self._occluded
        self._light = cfg.lighting
        self._light_rng = self._stream(cfg.run.seed, 3)
        # The start distribution ([start] distribution): its own stream, so turning it on
        # shifts no other; the nominal start and the desired pose it is drawn around.
        self._start_rng = self._stream(cfg.run.seed, 4)
        self._nominal_start = poses.pose_from_xyz_rpy(cfg.start.position, cfg.start.rpy_deg)
        self._desired_pose = poses.pose_from_xyz_rpy(cfg.desired.position, cfg.desired.rpy_deg)
        #: oMc (4, 4) of the current episode's start as requested of the plant (the arm's IK
        #: reaches it to its tolerance): the configured start, or the one drawn at the reset.
        self.start_pose = self._nominal_start.copy()
        #: Draws the current episode's start took (1 without a distribution; see reset).
        self.start_attempts = 1

    # -- construction ----------------------------------------------------------------------
    @staticmethod
    def _stream(seed: int, child: int) -> np.random.Generator:
        """Child ``child`` of the run's seed sequence: 0 the pixel noise, 1 the controller
        (``controllers.ControllerContext``), 2 the dropped frames, 3 the lighting, 4 the start
        distribution; each feature has its own, so turning one on shifts no other stream."""
        return np.random.default_rng(np.random.SeedSequence(seed).spawn(child + 1)[child])

    def _measure_goal(self) -> None:
        """s*, Z* and the desired image: rendered at the desired pose, measured noise-free."""
        cfg = self.config
        self.task.set_start_pose(cfg.desired.position, cfg.desired.rpy_deg)
        ts = self._env.reset()
        oMc_d = ts.observation["camera_pose"]
        self.features.seed(oMc_d)
        image = self._through_lens(ts.observation["image"])
        uv, visible, Z, _ = self.features.measure(image, oMc_d, noisy=False)
        if not np.all(visible):
            raise ConfigError(f"the desired pose sees only {int(visible.sum())} of "
                              f"{len(visible)} target points", self.source, "desired",
                              cfg.desired.model_dump())
        if not np.all(np.isfinite(Z)):
            Z = self.features.true_depth(oMc_d) * cfg.depth.factor
        self.uv_desired, self.Z_desired = uv, Z
        self.desired_image = image
        self.task.set_start_pose(cfg.start.position, cfg.start.rpy_deg)

    def _occluded(self, oMc: np.ndarray) -> np.ndarray:
        """(N,) bool: which target points the occluder hides from the camera at oMc."""
        wMo = self.occluder.wMo
        camera_w = wMo[:3, :3] @ oMc[:3, 3] + wMo[:3, 3]
        return self.occluder.hides(self._points_w, camera_w)

    def _through_lens(self, image: np.ndarray) -> np.ndarray:
        """The render as the distorted camera sees it (unchanged for an ideal pinhole, and for
        the black stand-in of a run that renders nothing)."""
        if self._lens_maps is None or not self.task.render_images:
            return image
        return self._lens_maps.apply(image)

    def _make_areas(self) -> None:
        cfg = self.config
        self.grid = Grid(cfg.scene.width, cfg.scene.height, cfg.rl.cell_px)
        self.tracked_index = cfg.rl.tracked_index
        tracked = self.uv_desired[self.tracked_index]
        self.area1 = Area.around(self.grid, tracked, cfg.rl.area1_cells)
        self.area2 = Area.around(self.grid, tracked, cfg.rl.area2_cells)
        # Only a controller that switches on the areas needs them inside the grid (IBVS with
        # a close desired pose must not need area overrides it never uses).
        if controllers.get(cfg.controller.kind).two_step:
            self.check_areas()

    def check_areas(self) -> None:
        """ConfigError unless both RL areas, centred on the tracked feature's desired cell,
        lie inside the grid (the hybrid's switch; a Gym env's Eq 18 reward or area-1 goal)."""
        cfg = self.config
        for key, area in (("rl.area1_cells", self.area1), ("rl.area2_cells", self.area2)):
            c0, r0, c1, r1 = area.bounds
            if c0 < 0 or r0 < 0 or c1 >= self.grid.ncols or r1 >= self.grid.nrows:
                raise ConfigError(f"leaves the {self.grid.ncols} x {self.grid.nrows} grid, centred on "
                                  f"the tracked feature's desired cell {area.center}",
                                  self.source, key, list(getattr(cfg.rl, key.split(".")[1])),
                                  related=("desired.position", "desired.rpy_deg", "rl.tracked_index",
                                           "rl.cell_px", "scene.width", "scene.height"))

    def controller_context(self, rehearse: bool = True) -> controllers.ControllerContext:
        """What a controller builder needs of this task (``vsrl.servo.registry``)."""
        return controllers.ControllerContext(
            intrinsics=self.intrinsics_ctrl, uv_desired=self.uv_desired, Z_desired=self.Z_desired,
            points_o=self.features.points_o, grid=self.grid, area1=self.area1, area2=self.area2,
            seed=self.config.run.seed, rehearse=rehearse,
            source=self.source)

    # -- the parts, for telemetry and benchmarks -------------------------------------------
    @property
    def dm_env(self):
        """The dm_control environment (physics + task)."""
        return self._env

    @property
    def physics(self):
        return self._env.physics

    @property
    def task(self):
        return self._env.task

    @property
    def n_joints(self) -> int:
        return int(self._env.physics.model.nq)

    def world_camera_pose(self, step: ServoStep) -> np.ndarray:
        """wMc (4, 4) of an observation: its camera in the MuJoCo world."""
        return self.task.wMo @ step.camera_pose

    def link_positions(self) -> np.ndarray:
        """(K, 3) world positions of the arm's joints and the optical frame, now [m]."""
        return self.task.plant.link_positions(self.physics)

    def target_points_w(self) -> np.ndarray:
        return self.physics.target_points_w()

    @property
    def scene_geometry(self) -> SceneGeometry:
        """The scene's visible geoms as meshes per body (``vsrl.sim.scene_geometry``), read off
        the compiled model on first use, for the recorder."""
        if getattr(self, "_scene_geometry", None) is None:
            self._scene_geometry = scene_geometry(self.physics.model)
        return self._scene_geometry

    def body_poses(self) -> tuple[np.ndarray, np.ndarray]:
        """World poses now of the bodies of :attr:`scene_geometry`: positions (B, 3) [m] and
        quaternions (B, 4) (w, x, y, z)."""
        return self.scene_geometry.body_poses(self.physics.data)

    def areas_px(self) -> list[tuple[str, tuple]]:
        """The areas of interest as named pixel rectangles (figures, recorder)."""
        return [("area 1", self.area1.pixel_rect(self.grid)), ("area 2", self.area2.pixel_rect(self.grid))]

    def recorder_setup(self) -> dict:
        """Keyword arguments of a recorder's ``log_setup`` for this task."""
        K, cfg = self.intrinsics, self.config
        return dict(image_size=(cfg.scene.width, cfg.scene.height), fu=K.fu, fv=K.fv, u0=K.u0,
                    v0=K.v0, grid_cell_px=cfg.rl.cell_px, areas_px=self.areas_px(),
                    desired_uv=self.uv_desired, target_points_w=self.target_points_w(),
                    scene=self.scene_geometry.as_arrays(self.physics.data))

    # -- the episode -----------------------------------------------------------------------
    @property
    def start_xyz_rpy(self) -> tuple[np.ndarray, np.ndarray]:
        """The current episode's start (:attr:`start_pose`) as position (3,) [m] and
        roll/pitch/yaw (3,) [deg] in frame o."""
        return poses.xyz_rpy_from_pose(self.start_pose)

    def reset(self, seed: int | None = None) -> ServoStep:
        """Start an episode at the configured start pose, or at one drawn from the start
        distribution; ``seed`` re-seeds the pixel noise, the task's generator and the start
        draw (None keeps their streams going: the next start of the same stream).

        Raises PlantError for a configured start the arm cannot reach, and ConfigError
        (key start.max_attempts) when no drawn start is valid in ``start.max_attempts``
        draws (:meth:`_reset_drawn`)."""
        if seed is not None:
            self.features.noise.rng = self._stream(seed, 0)
            self._drop_rng = self._stream(seed, 2)
            self._light_rng = self._stream(seed, 3)
            self._start_rng = self._stream(seed, 4)
            self.task._random = np.random.RandomState(seed)  # dm_control keeps it private
        if self.config.lighting.randomize:
            self.lighting.apply(self._light.draw(self._light_rng))
        elif self.lighting.state != LightingState():
            self.lighting.apply(LightingState())  # a step of the last episode is undone
        if self.occluder is not None:
            self.occluder.active = False  # the reset parks it (mocap back to the model's pose)
        if self.config.start.distribution == "none":
            ts = self._env.reset()
            # The task's start (the configured one, unless a caller moved it).
            self.start_pose = poses.pose_from_xyz_rpy(self.task.config.start_xyz_o,
                                                      self.task.config.start_rpy_deg)
        else:
            ts = self._reset_drawn()
        self.features.seed(ts.observation["camera_pose"])
        self._lost_for = self._stale_for = 0
        self._last = self._observe(ts.observation, iteration=1, plant_status=Status.OK, previous=None)
        return self._last

    def _reset_drawn(self):
        """Reset the scene at a start drawn from the start distribution (``[start]``): draws
        from the start stream until one sees every target point in front of the camera and
        inside the image shrunk by ``margin_px`` (``draw_valid``) and the plant reaches it
        (an arm's IK may not: PlantError, drawn again); each draw counts against
        ``max_attempts``. The dm_control TimeStep of the accepted start."""
        start = self.config.start
        reached: list = []
        unreachable = 0

        def reset_at(oMc: np.ndarray) -> bool:
            nonlocal unreachable
            self.task.set_start_pose(*poses.xyz_rpy_from_pose(oMc))
            try:
                reached.append(self._env.reset())
            except PlantError:
                unreachable += 1
                return False
            return True

        try:
            oMc, attempts = draw_valid(start.shape, self._start_rng, start_oMc=self._nominal_start,
                                       desired_oMc=self._desired_pose, points_o=self.features.points_o,
                                       intrinsics=self.intrinsics, margin_px=start.margin_px,
                                       max_attempts=start.max_attempts,
                                       min_visible=start.min_visible, accept=reset_at)
        except StartError:
            raise ConfigError(
                f"no start drawn from the {start.distribution!r} distribution in "
                f"{start.max_attempts} draws sees "
                f"{'every target point' if start.min_visible is None else f'{start.min_visible} target points'}"
                f" inside the image shrunk by "
                f"start.margin_px = {start.margin_px:g} px and is reachable ({unreachable} draws "
                f"seeing enough points were out of the plant's reach); lower start.margin_px "
                f"or start.min_visible, narrow the distribution or raise start.max_attempts", self.source,
                "start.max_attempts", start.max_attempts) from None
        finally:
            # The task's own start stays the configured one (e.g. for _measure_goal's restore).
            self.task.set_start_pose(start.position, start.rpy_deg)
        self.start_pose, self.start_attempts = oMc, attempts
        return reached[-1]

    # -- observations from outside (a ROS camera, vsrl.ros.servo_node) -------------------------
    def begin_external(self, seed: int | None, oMc_seed: np.ndarray | None = None) -> None:
        """Start an episode whose observations come from elsewhere (:meth:`observe_external`):
        the same seeding as :meth:`reset` (pixel noise, dropped frames), the tracker's
        identities seeded at ``oMc_seed`` (default: :attr:`start_pose`, the configured start),
        nothing rendered or measured here. The scene itself stays where it is."""
        if seed is not None:
            self.features.noise.rng = self._stream(seed, 0)
            self._drop_rng = self._stream(seed, 2)
        self.features.seed(self.start_pose if oMc_seed is None else oMc_seed)
        self._lost_for = self._stale_for = 0
        self._last = None

    def observe_external(self, image: np.ndarray, oMc: np.ndarray | None,
                         joint_positions: np.ndarray | None = None,
                         joint_velocities: np.ndarray | None = None) -> ServoStep:
        """Measure one observation that came from outside, as :meth:`reset` (the first after
        :meth:`begin_external`) or :meth:`step` (the later ones) measure theirs: the feature
        pipeline, latency and drops, the error norm, the status (converged, target lost,
        budget) and the reward. ``image`` (H, W[, 3]) uint8 as the camera saw it (its lens
        already in it); ``oMc`` (4, 4) the camera pose in frame o, or None where no pose is
        known (pixel features with PnP or constant depth need none; its rows then hold NaN).
        Afterwards :meth:`command` gates a twist for this observation."""
        n = 0 if joint_positions is None else len(joint_positions)
        unknown = np.full((4, 4), np.nan)
        raw = {"image": image, "camera_pose": unknown if oMc is None else np.asarray(oMc, float),
               "joint_positions": np.zeros(n) if joint_positions is None else np.asarray(joint_positions, float),
               "joint_velocities": (np.zeros(n) if joint_velocities is None
                                    else np.asarray(joint_velocities, float))}
        previous = self._last
        iteration = 1 if previous is None else previous.iteration + 1
        self._last = self._observe(raw, iteration, Status.OK, previous)
        return self._last

    def command(self, twist: np.ndarray) -> np.ndarray:
        """The twist (6,) the environment applies for ``twist`` in the current observation:
        zero once the episode is over, while no feature is visible (nothing to servo on) and
        after ``controller.stale_iterations`` stale measurements in a row (a servo interface
        halts rather than act on old data)."""
        last = self._last
        if last is None or last.last or last.features.n_visible == 0:
            return np.zeros(6)
        if last.features.stale and self._stale_for >= self.config.controller.stale_iterations:
            return np.zeros(6)
        return np.asarray(twist, dtype=float)

    def step(self, twist: np.ndarray) -> ServoStep:
        """Apply ``command(twist)`` for one control period; the next observation."""
        if self._last is None or self._last.last:
            raise RuntimeError("the episode is over (or not started): call reset() first")
        if self._light.step_iteration and self._last.iteration + 1 == self._light.step_iteration:
            now = self.lighting.state
            self.lighting.apply(dataclasses.replace(now, intensity=now.intensity * self._light.step_factor))
        if self.occluder is not None:
            self.occluder.place(self._last.iteration + 1)
        ts = self._env.step(self.command(twist))
        plant = Status(int(ts.observation["status"]))
        self._last = self._observe(ts.observation, self._last.iteration + 1, plant, self._last)
        return self._last

    def _observe(self, raw: dict, iteration: int, plant_status: Status,
                 previous: ServoStep | None) -> ServoStep:
        cfg = self.config.controller
        oMc = raw["camera_pose"]
        if self._lens_maps is not None:
            raw = {**raw, "image": self._through_lens(raw["image"])}
        if plant_status != Status.OK or iteration > self.max_iterations:
            # Not measured: no controller sees it (after physics_error it is MuJoCo's reset).
            n = len(self.uv_desired)
            status = plant_status.label if plant_status != Status.OK else MAX_ITERATIONS
            features = ServoObservation(uv=np.full((n, 2), np.nan), visible=np.zeros(n, bool),
                                        depth=np.full(n, np.nan))
            return ServoStep(features=features, image=raw["image"], camera_pose=oMc,
                             joint_positions=raw["joint_positions"],
                             joint_velocities=raw["joint_velocities"], error_norm=math.nan,
                             reward=math.nan, iteration=iteration, status=status)
        uv, visible, Z_hat, stale = self._deliver(raw["image"], oMc, first=previous is None)
        self._stale_for = self._stale_for + 1 if stale else 0
        seen = visible.tolist()  # a few points: Python's all / any beat numpy's reductions
        all_visible = all(seen)
        enorm = error_norm(uv, self.uv_desired) if all_visible else math.nan
        converged = all_visible and enorm < cfg.tolerance_px
        self._lost_for = 0 if any(seen) else self._lost_for + 1
        if converged:
            status = CONVERGED
        elif self._lost_for >= cfg.lost_target_iterations:
            status = TARGET_LOST
        elif self._stale_for >= cfg.lost_target_iterations:
            status = STALE_MEASUREMENTS
        else:
            status = RUNNING
        # The pipeline's arrays are fresh (noise, filter and depth factor each make new
        # ones), so the observation takes them over without copies; shapes are the pipeline's.
        features = ServoObservation.owning(np.asarray(uv, dtype=float), np.asarray(visible, dtype=bool),
                                           np.asarray(Z_hat, dtype=float), converged, stale)
        return ServoStep(features=features, image=raw["image"], camera_pose=oMc,
                         joint_positions=raw["joint_positions"],
                         joint_velocities=raw["joint_velocities"], error_norm=enorm,
                         reward=math.nan if stale else self._reward(previous, features),
                         iteration=iteration, status=status)

    def _deliver(self, image: np.ndarray, oMc: np.ndarray, first: bool):
        """The measurement the controller sees now: (uv, visible, Z_hat, stale).

        A frame is measured when it is taken (the tracker follows every frame that arrives) and
        delivered ``latency_iterations`` later; a lost frame (``drop_probability``, never the
        first) is not measured, and when its turn comes the last delivered measurement is given
        again, flagged stale. The first measurement fills the delay line: before the start the
        camera rested at the start pose, so the frames "before" it measured the same."""
        f = self.config.features
        dropped = not first and f.drop_probability > 0.0 and self._drop_rng.random() < f.drop_probability
        measured = None if dropped else self.features.measure(image, oMc)[:3]
        if first:
            self._delay.clear()
            self._delay.extend([measured] * self._delay.maxlen)
        else:
            self._delay.append(measured)
        oldest = self._delay[0]
        if oldest is None:
            return (*self._delivered, True)
        self._delivered = oldest
        return (*oldest, False)

    def _reward(self, previous: ServoStep | None, now: ServoObservation) -> float:
        i = self.tracked_index
        if previous is None or not (previous.features.visible[i] and now.visible[i]):
            return math.nan
        before = self.grid.cell_of(*previous.features.uv[i].tolist())
        after = self.grid.cell_of(*now.uv[i].tolist())
        return eq18_reward(before, after, self.area1)

    def close(self) -> None:
        """Release the renderer and the physics now (a worker runs many episodes, and EGL
        contexts left to the garbage collector pile up)."""
        try:
            if self.task.camera is not None:
                self.task.camera.close()
            self.physics.free()
        except Exception:  # noqa: BLE001 - best effort
            pass

    def __enter__(self) -> "ServoEnv":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
