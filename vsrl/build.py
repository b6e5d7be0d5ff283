"""Wiring a validated task config into the objects of one episode: the dm_control
environment, the feature pipeline, the disturbances and the controller.

Interpretations (DESIGN.md): the desired features s* come from the image rendered at the
desired pose (the paper's prerecorded target image); the feature tracker is seeded with the
projection of the target at the known start pose, the robot's only prior; the controller gets
the possibly miscalibrated intrinsics, the renderer always the true ones.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import torch

from vsrl import control as ctl
from vsrl.config import ConfigError, TaskConfig
from vsrl.control.rehearsal import RehearsalConfig
from vsrl.control.rehearsal import rehearse as run_rehearsal
from vsrl.sim import poses
from vsrl.sim.task import SceneConfig, make_environment
from vsrl.vision import (DepthEstimator, ExactFeatures, Intrinsics, PixelNoise, PointTracker,
                         detect_blobs, transform_points)


@dataclass
class FeaturePipeline:
    """Turns an observation into measured features (pixels, visibility, estimated depths)."""

    source: str  # "pixels" or "exact"
    intrinsics: Intrinsics  # true camera
    intrinsics_ctrl: Intrinsics  # what the controller believes
    points_o: np.ndarray  # (N, 3) target points in the paper frame o [m]
    tracker: PointTracker
    exact: ExactFeatures
    noise: PixelNoise
    depth: DepthEstimator
    threshold: float | None
    min_area: float
    max_area: float
    filter_iterations: int = 1
    _history: list = dataclasses.field(default_factory=list)

    def seed(self, oMc: np.ndarray) -> None:
        """Seed identities from the raw projection at a known pose (points may be off-image)."""
        P_c = transform_points(poses.inverse(oMc), self.points_o)
        in_front = P_c[:, 2] > 1e-6
        pred = np.full((len(P_c), 2), np.nan)
        pred[in_front] = self.intrinsics.project(P_c[in_front])
        self.tracker.reset(pred)
        self.depth.reset()
        self._history.clear()

    def _smooth(self, uv: np.ndarray, visible: np.ndarray) -> np.ndarray:
        """Moving average over the last `filter_iterations` measurements of each visible
        point (a point's history restarts when it leaves the view)."""
        self._history.append(uv)
        del self._history[:-self.filter_iterations]
        stack = np.array(self._history)
        out = np.full_like(uv, np.nan)
        for i in np.flatnonzero(visible):
            col = stack[:, i, :]
            seen = np.all(np.isfinite(col), axis=1)
            # Only the trailing run of frames in which the point was seen.
            start = len(seen) - int(np.argmin(seen[::-1])) if not seen.all() else 0
            out[i] = col[start:].mean(axis=0)
        return out

    def true_depth(self, oMc: np.ndarray) -> np.ndarray:
        return transform_points(poses.inverse(oMc), self.points_o)[:, 2]

    def measure(self, image: np.ndarray, oMc: np.ndarray, noisy: bool = True):
        """(uv (N,2) measured with noise, visible (N,), Z_hat (N,), uv_clean (N,2))."""
        if self.source == "pixels":
            centroids, _ = detect_blobs(image, threshold=self.threshold, min_area=self.min_area,
                                        max_area=self.max_area)
            uv, visible = self.tracker.update(centroids)
        else:
            uv, visible, _ = self.exact.measure(oMc)
        uv_meas = self.noise.apply(uv) if noisy else uv.copy()
        if self.filter_iterations > 1:
            uv_meas = self._smooth(uv_meas, visible)
        Z_hat = self.depth.estimate(uv_meas, visible, self.intrinsics_ctrl, self.points_o,
                                    true_depth=self.true_depth(oMc))
        return uv_meas, visible, Z_hat, uv


@dataclass
class Episode:
    """Everything one run needs."""

    config: TaskConfig
    env: object  # dm_control control.Environment
    features: FeaturePipeline
    controller: object  # HybridController or IBVS
    uv_desired: np.ndarray
    Z_desired: np.ndarray
    grid: ctl.Grid
    area1: ctl.Area
    area2: ctl.Area
    desired_image: np.ndarray
    rehearsal: dict


def scene_config(cfg: TaskConfig, source: str = "<config>") -> SceneConfig:
    return SceneConfig(plant=cfg.scene.plant, target=cfg.scene.target, width=cfg.scene.width,
                       height=cfg.scene.height, greyscale=cfg.scene.greyscale,
                       fovy_deg=cfg.scene.fovy_deg, model_file=_model_file(cfg, source),
                       control_dt=cfg.scene.control_dt,
                       physics_substeps=cfg.scene.physics_substeps,
                       remap_substeps=cfg.scene.remap_substeps, start_xyz_o=cfg.start.position,
                       start_rpy_deg=cfg.start.rpy_deg)


def _model_file(cfg: TaskConfig, source: str) -> str:
    """Resolve scene.model_file against the task file's folder, then the repository."""
    name = cfg.scene.model_file
    if not name:
        return ""
    from pathlib import Path

    from vsrl.sim.assets import MODELS_DIR

    candidates = [Path(name)]
    if not Path(name).is_absolute():
        candidates = [Path(source).parent / name, MODELS_DIR.parent / name, Path.cwd() / name]
    for path in candidates:
        if path.is_file():
            return str(path.resolve())
    raise ConfigError("model file not found", source, "scene.model_file", name)


def ibvs_config(cfg: TaskConfig) -> ctl.IBVSConfig:
    i = cfg.ibvs
    adaptive = None if i.adaptive is None else ctl.AdaptiveGain(i.adaptive.lam_0, i.adaptive.lam_inf,
                                                                i.adaptive.slope)
    return ctl.IBVSConfig(lam=i.lam, dt=cfg.scene.control_dt, interaction=i.interaction,
                          max_linear=i.max_linear, max_angular=math.radians(i.max_angular_deg),
                          adaptive=adaptive, translation_only=i.translation_only)


def make_nnrl(cfg: TaskConfig, grid: ctl.Grid, area: ctl.Area, uv_desired: np.ndarray,
              rng: np.random.Generator, torch_gen: torch.Generator) -> ctl.NNRLController:
    rl = cfg.rl
    magnitude = tuple(math.radians(m) for m in rl.magnitude) if rl.actions == "angular" else rl.magnitude
    actions = ctl.ActionSet(kind=rl.actions, magnitude=magnitude)
    net = rl.network
    qnet = ctl.QNetwork(grid.shape, actions.n, ctl.QNetConfig(hidden=net.hidden, optimizer=net.optimizer,
                                                             lr=net.lr, epochs=net.epochs), torch_gen)
    db = rl.database
    database = ctl.SampleDatabase(capacity=db.capacity, threshold=db.threshold, w_e1=db.weights[0],
                                  w_e2=db.weights[1], w_e3=db.weights[2], grid_shape=grid.shape,
                                  n_actions=actions.n)
    agent_cls = ctl.NNQLearning if rl.algorithm == "q_learning" else ctl.NNSarsa
    agent = agent_cls(qnet, database, ctl.AgentConfig(alpha=rl.alpha, gamma=rl.gamma, epsilon=rl.epsilon), rng)
    return ctl.NNRLController(agent, grid, area, actions,
                              ctl.NNRLConfig(hold=rl.hold, hold_iterations=rl.hold_iterations,
                                             max_hold=rl.max_hold, tracked_index=rl.tracked_index,
                                             background_training=rl.background_training),
                              uv_desired=uv_desired)


def build_episode(cfg: TaskConfig, source: str = "<config>", rehearse: bool = True) -> Episode:
    """Build the environment and controller; render the desired image to get s* and Z*.
    `rehearse=False` skips the grid-world warm start (a resumed run loads its network)."""
    seeds = np.random.SeedSequence(cfg.run.seed).spawn(2)
    noise_rng, agent_rng = (np.random.default_rng(s) for s in seeds)
    torch_gen = torch.Generator().manual_seed(cfg.run.seed)

    env = make_environment(scene_config(cfg, source), seed=cfg.run.seed)
    physics = env.physics
    max_w, max_h = int(physics.model.vis.global_.offwidth), int(physics.model.vis.global_.offheight)
    if cfg.scene.width > max_w or cfg.scene.height > max_h:
        raise ConfigError(f"image size exceeds the renderer's off-screen buffer {max_w} x {max_h}",
                          source, "scene.width x scene.height", f"{cfg.scene.width} x {cfg.scene.height}")
    intrinsics = Intrinsics.from_fovy(cfg.scene.fovy_deg, cfg.scene.width, cfg.scene.height)
    intrinsics_ctrl = intrinsics.with_errors(*cfg.disturbances.calibration)
    wMo = physics.paper_world_pose()
    points_w = physics.target_points_w()
    points_o = transform_points(poses.inverse(wMo), points_w)

    f = cfg.features
    pipeline = FeaturePipeline(
        source=f.source, intrinsics=intrinsics, intrinsics_ctrl=intrinsics_ctrl, points_o=points_o,
        tracker=PointTracker(points_o[:, :2], gate_px=f.gate_px),
        exact=ExactFeatures(points_o, intrinsics), noise=PixelNoise(cfg.disturbances.noise_sigma_px, noise_rng),
        depth=DepthEstimator(cfg.depth.mode, factor=cfg.depth.factor, constant=cfg.depth.constant_m),
        threshold=f.threshold, min_area=f.min_area_px, max_area=f.max_area_px,
        filter_iterations=f.filter_iterations)

    # The prerecorded target image: render at the desired pose, extract s* from its pixels.
    env.task.set_start_pose(cfg.desired.position, cfg.desired.rpy_deg)
    ts = env.reset()
    oMc_d = ts.observation["camera_pose"]
    pipeline.seed(oMc_d)
    uv_desired, visible_d, Z_desired, _ = pipeline.measure(ts.observation["image"], oMc_d, noisy=False)
    if not np.all(visible_d):
        raise ConfigError(f"the desired pose sees only {int(visible_d.sum())} of "
                          f"{len(visible_d)} target points", source, "desired", cfg.desired.model_dump())
    if not np.all(np.isfinite(Z_desired)):
        Z_desired = pipeline.true_depth(oMc_d) * cfg.depth.factor
    desired_image = ts.observation["image"]
    env.task.set_start_pose(cfg.start.position, cfg.start.rpy_deg)
    # Exact features need no pixels: render only if something will show the images.
    env.task.render_images = f.source == "pixels" or cfg.run.rerun != "off"

    grid = ctl.Grid(cfg.scene.width, cfg.scene.height, cfg.rl.cell_px)
    tracked = uv_desired[cfg.rl.tracked_index]
    area1 = ctl.Area.around(grid, tracked, cfg.rl.area1_cells)
    area2 = ctl.Area.around(grid, tracked, cfg.rl.area2_cells)
    for key, area in (("rl.area1_cells", area1), ("rl.area2_cells", area2)):
        c0, r0, c1, r1 = area.bounds
        if c0 < 0 or r0 < 0 or c1 >= grid.ncols or r1 >= grid.nrows:
            raise ConfigError(f"the area centred on the tracked feature's desired cell "
                              f"{area.center} leaves the {grid.ncols} x {grid.nrows} grid",
                              source, key, list(getattr(cfg.rl, key.split(".")[1])))

    ibvs = ctl.IBVS(ibvs_config(cfg), intrinsics_ctrl, uv_desired, Z_desired)
    rehearsal: dict = {}
    if cfg.controller.kind == "hybrid":
        nnrl = make_nnrl(cfg, grid, area1, uv_desired, agent_rng, torch_gen)
        # Rehearse toward the smaller area: it is nested in the other, so its policy serves both.
        smaller = min((area1, area2), key=lambda a: a.size_cells[0] * a.size_cells[1])
        rehearsal = run_rehearsal(nnrl, smaller, tracked, intrinsics_ctrl,
                             RehearsalConfig(episodes=cfg.rl.rehearsal_episodes if rehearse else 0,
                                             max_steps=cfg.rl.rehearsal_max_steps,
                                             depth_m=float(np.mean(Z_desired))), agent_rng)
        controller = ctl.HybridController(nnrl, ibvs, area1, area2,
                                          ctl.HybridConfig(tolerance_px=cfg.controller.tolerance_px))
    else:
        controller = ibvs
    return Episode(cfg, env, pipeline, controller, uv_desired, Z_desired, grid, area1, area2,
                   desired_image, rehearsal)
