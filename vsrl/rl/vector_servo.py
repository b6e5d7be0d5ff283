"""N free-camera servo tasks with exact features, stepped as one batch on numpy arrays.

:class:`BatchServo` is the batched form of ``vsrl.servo.env.ServoEnv`` for the configs it can
reproduce (:func:`check_batchable`): a free camera (``scene.plant = "free"``), exact features,
no latency, drops, filter, occluder or lens. Per member it does what one ServoEnv does:

* the start: the task's ``[start]`` pose (or a draw of its start distribution, from the same
  seed stream as ServoEnv);
* a step: the twist zeroed while no feature is visible (``ServoEnv.command``), a non-finite one
  refused (status ``invalid_command``), else the pose moved by the SE(3) exponential map of
  ``vsrl.sim.batch_free_camera`` over ``scene.control_dt``;
* a measurement: the exact projection and field-of-view test (``vsrl.vision.batch_camera``), the
  pixel noise of ``disturbances.noise_sigma_px`` drawn from the member's own stream (child 0 of
  ``SeedSequence(seed)``, the numbers ServoEnv draws), the depth estimate (modes "true" and
  "constant"; "pnp" gives none, see :attr:`BatchServo.depth_available`);
* the error norm |s - s*| (Eq 1, NaN unless every point is visible), Eq 18's reward on the
  tracked feature's cell (NaN where undefined), and the status of ``ServoEnv._observe``:
  converged, target_lost, max_iterations (the observation past ``max_iterations`` steps is not
  measured), invalid_command; running otherwise.

s*, Z*, the intrinsics (true and the controller's), the grid and area 1 are those ServoEnv
measures for the config (the exact projection at the desired pose); the scene's geometry (the
paper's world frame, the target points) is read from the task's MJCF without rendering.

:func:`run_controller` runs a batched controller (``vsrl.control.batch_ibvs``/``batch_pbvs``)
on every member to the end of its episode, as ``vsrl.servo.episode.run_episode`` runs one.
Shapes: N members, n target points; poses in the paper's world frame o.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Callable

import mujoco
import numpy as np

from vsrl.control import Area, Grid
from vsrl.control.batch_ibvs import BatchControl
from vsrl.control.reward import RewardConfig
from vsrl.servo.config import ConfigError, TaskConfig
from vsrl.servo.env import camera_settings, scene_config
from vsrl.sim import assets, poses
from vsrl.sim import batch_free_camera
from vsrl.sim import batch_start
from vsrl.sim.start_distribution import StartError
from vsrl.sim.task import PAPER_WORLD_SITE, scene_file
from vsrl.vision import DepthEstimator, transform_points
from vsrl.vision.batch_camera import BatchPixelNoise, exact_features

RUNNING, CONVERGED, TARGET_LOST, MAX_ITERATIONS, INVALID_COMMAND, NO_COMMAND = range(6)
#: Status codes -> ServoEnv's status labels (``vsrl.servo.env``; "no_command" is the episode
#: loop's, ``vsrl.servo.episode.NO_COMMAND``).
STATUS_NAMES = ("running", "converged", "target_lost", "max_iterations", "invalid_command",
                "no_command")
#: Seed-sequence child of the start distribution's draws (ServoEnv's stream 4).
START_STREAM = 4


def check_batchable(cfg: TaskConfig, source: str = "<config>") -> None:
    """Raise ConfigError (naming the key) for a config whose single environment the batch
    cannot reproduce exactly. Lighting is accepted: it changes rendered images only, which
    exact features never look at."""
    f = cfg.features
    refusals = [
        (cfg.scene.plant != "free", "scene.plant", cfg.scene.plant,
         'the batch moves free cameras only (set scene.plant = "free")'),
        (f.source != "exact", "features.source", f.source,
         'the batch measures exact features only (set features.source = "exact")'),
        (f.latency_iterations != 0, "features.latency_iterations", f.latency_iterations,
         "latency is not batched"),
        (f.drop_probability != 0.0, "features.drop_probability", f.drop_probability,
         "dropped frames are not batched"),
        (f.filter_iterations != 1, "features.filter_iterations", f.filter_iterations,
         "the moving-average filter is not batched"),
        (cfg.occluder.enabled, "occluder.enabled", cfg.occluder.enabled, "the occluder is not batched"),
    ]
    for bad, key, value, why in refusals:
        if bad:
            raise ConfigError(why, source, key, value)
    lens = camera_settings(cfg, source).lens
    if not lens.is_identity:
        raise ConfigError("lens distortion is not batched", source, "camera.distortion",
                          list(lens.coefficients.tolist()))


def start_distribution(cfg: TaskConfig):
    """The task's start distribution (``[start] distribution``: a ``StartBox`` or ``StartShell``),
    or None for the fixed ``[start]`` pose."""
    return cfg.start.shape


@dataclass(frozen=True)
class TaskGeometry:
    """What ServoEnv measures of a config before its first episode (module docstring).

    Attributes: points_o (n, 3) [m]; intrinsics (true) and intrinsics_ctrl (the controller's);
    start_oMc, desired_oMc (4, 4); uv_desired (n, 2) [px]; Z_desired (n,) [m]; grid, area1,
    tracked_index (the NN-RL geometry of Eq 18).
    """

    points_o: np.ndarray
    intrinsics: object
    intrinsics_ctrl: object
    start_oMc: np.ndarray
    desired_oMc: np.ndarray
    uv_desired: np.ndarray
    Z_desired: np.ndarray
    grid: Grid
    area1: Area
    tracked_index: int

    @classmethod
    def from_config(cls, cfg: TaskConfig, source: str = "<config>") -> "TaskGeometry":
        camera = camera_settings(cfg, source)
        intrinsics = camera.intrinsics
        intrinsics_ctrl = intrinsics.with_errors(*cfg.disturbances.calibration)
        model = assets.compile_scene(cfg.scene.plant, cfg.scene.target,
                                     path=scene_file(scene_config(cfg, source, camera)))
        data = mujoco.MjData(model)
        mujoco.mj_kinematics(model, data)
        wMo = _site_pose(model, data, PAPER_WORLD_SITE)
        names = [model.site(i).name for i in range(model.nsite)]
        ids = sorted((int(s.split("_")[1]), i) for i, s in enumerate(names) if s.startswith("point_"))
        points_w = np.array([data.site_xpos[i] for _, i in ids])
        points_o = transform_points(poses.inverse(wMo), points_w)
        start = poses.pose_from_xyz_rpy(cfg.start.position, cfg.start.rpy_deg)
        desired = poses.pose_from_xyz_rpy(cfg.desired.position, cfg.desired.rpy_deg)
        uv, visible, Z = exact_features(desired[None, :3, :3], desired[None, :3, 3], points_o, intrinsics)
        uv, visible, Z = uv[0], visible[0], Z[0]
        if not np.all(visible):
            raise ConfigError(f"the desired pose sees only {int(visible.sum())} of "
                              f"{len(visible)} target points", source, "desired",
                              cfg.desired.model_dump())
        depth = DepthEstimator.from_settings(cfg.depth)
        Z_d = depth.estimate(uv, visible, intrinsics_ctrl, points_o,
                             true_depth=Z if depth.mode == "true" else None)
        if not np.all(np.isfinite(Z_d)):
            Z_d = Z * cfg.depth.factor
        grid = Grid(cfg.scene.width, cfg.scene.height, cfg.rl.cell_px)
        tracked = cfg.rl.tracked_index
        area1 = Area.around(grid, uv[tracked], cfg.rl.area1_cells)
        return cls(points_o, intrinsics, intrinsics_ctrl, start, desired, uv, Z_d, grid, area1, tracked)


def _site_pose(model, data, name: str) -> np.ndarray:
    i = model.site(name).id
    return poses.make_pose(data.site_xmat[i].reshape(3, 3), data.site_xpos[i])


def _stream(seed: int, child: int) -> np.random.Generator:
    """``ServoEnv._stream(seed, child)``: child ``child`` of ``SeedSequence(seed)``, built
    directly from its spawn key (what ``spawn`` gives it) instead of spawning ``child + 1``
    children, which costs a batch of thousands of members a second per seeded reset
    (tests/test_vector_env.py checks the streams are the same)."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(child,)))


class BatchServo:
    """N servo tasks of one config (module docstring).

    Args:
        cfg, source: a validated task config (``vsrl.servo.config.load_text``,
            ``vsrl.rl.gym_env.load_task``) and its file, for error messages.
        num_envs: N.
        geometry: a :class:`TaskGeometry` of the same config (built if None).

    State after :meth:`reset` / :meth:`step` (arrays over the N members): ``R`` (N, 3, 3) and
    ``p`` (N, 3), the camera poses oMc; ``uv`` (N, n, 2) [px] measured (NaN where not visible),
    ``visible`` (N, n), ``depth`` (N, n) [m] (NaN without a batched estimate), ``error_norm``
    (N,) [px], ``reward`` (N,) (Eq 18, NaN where undefined), ``status`` (N,) int8 (codes of
    :data:`STATUS_NAMES`), ``iteration`` (N,) (1 at reset); ``prev_uv``, ``prev_visible``: the
    observation before the last step.
    """

    def __init__(self, cfg: TaskConfig, num_envs: int, source: str = "<config>",
                 geometry: TaskGeometry | None = None):
        check_batchable(cfg, source)
        if isinstance(num_envs, bool) or int(num_envs) != num_envs or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        self.config, self.source = cfg, source
        self.num_envs = N = int(num_envs)
        self.geometry = g = geometry or TaskGeometry.from_config(cfg, source)
        self.points_o = g.points_o
        self.intrinsics, self.intrinsics_ctrl = g.intrinsics, g.intrinsics_ctrl
        self.uv_desired, self.Z_desired = g.uv_desired, g.Z_desired
        self.n_points = n = len(g.points_o)
        self.dt = float(cfg.scene.control_dt)
        self.tolerance_px = float(cfg.controller.tolerance_px)
        self.lost_budget = int(cfg.controller.lost_target_iterations)
        #: The iteration budget (``controller.max_iterations``, as ServoEnv.max_iterations).
        self.max_iterations = int(cfg.controller.max_iterations)
        self.distribution = start_distribution(cfg)
        self.depth_mode, self.depth_factor = cfg.depth.mode, float(cfg.depth.factor)
        self.depth_constant = float(cfg.depth.constant_m)
        #: Whether :attr:`depth` holds the single environment's estimate ("pnp" is not batched).
        self.depth_available = self.depth_mode in ("true", "constant")
        self._reward_cfg = RewardConfig()
        #: Compute Eq 18 every measurement (``reward``); a user of other rewards may turn it off.
        self.eq18 = True
        self.noise = BatchPixelNoise(cfg.disturbances.noise_sigma_px, N, n)
        self.start_rngs: list[np.random.Generator] = [None] * N
        # As a ServoEnv built from the config, a member never seeded draws from run.seed's
        # streams; they are made at its first reset (thousands of members cost a second).
        self._seeded = np.zeros(N, dtype=bool)
        self.R = np.broadcast_to(np.eye(3), (N, 3, 3)).copy()
        self.p = np.zeros((N, 3))
        self.uv = np.full((N, n, 2), np.nan)
        self.visible = np.zeros((N, n), dtype=bool)
        self.depth = np.full((N, n), np.nan)
        self.error_norm = np.full(N, np.nan)
        self.reward = np.full(N, np.nan)
        self.status = np.full(N, MAX_ITERATIONS, dtype=np.int8)  # not started: no step allowed
        self.iteration = np.zeros(N, dtype=np.int64)
        self.lost_for = np.zeros(N, dtype=np.int64)
        self.prev_uv, self.prev_visible = self.uv.copy(), self.visible.copy()
        #: Start attempts of the last draw per member (1 for the fixed start).
        self.start_attempts = np.ones(N, dtype=np.int64)
        self._all = np.arange(N)

    # -- seeds and starts ------------------------------------------------------------------
    def _seed(self, member: int, seed: int) -> None:
        self.noise.seed(member, _stream(seed, 0))
        if self.distribution is not None:  # the fixed start draws nothing
            self.start_rngs[member] = _stream(seed, START_STREAM)
        self._seeded[member] = True

    def _draw_starts(self, members: np.ndarray) -> None:
        """Drawn starts for ``members``, as ``ServoEnv._reset_drawn`` draws them (``draw_valid``
        on each member's start stream, with the config's margin, attempts and visibility rule;
        a free camera reaches every pose), batched (``vsrl.sim.batch_start``)."""
        g, start = self.geometry, self.config.start
        try:
            R, p, attempts = batch_start.draw_valid(
                self.distribution, [self.start_rngs[m] for m in members.tolist()],
                start_oMc=g.start_oMc, desired_oMc=g.desired_oMc, points_o=g.points_o,
                intrinsics=g.intrinsics, margin_px=start.margin_px, max_attempts=start.max_attempts,
                min_visible=start.min_visible)
        except StartError:
            raise ConfigError(f"no start drawn from the {start.distribution!r} distribution in "
                              f"{start.max_attempts} draws is valid", self.source,
                              "start.max_attempts", start.max_attempts) from None
        self.R[members], self.p[members], self.start_attempts[members] = R, p, attempts

    def reset(self, members=None, seeds=None) -> None:
        """Start the episodes of ``members`` (an index array; default all). ``seeds``: None, or
        a sequence aligned with ``members`` of ints or None: an int re-seeds that member's
        streams as ``ServoEnv.reset(seed)`` does; None keeps them going."""
        members = self._all if members is None else np.asarray(members, dtype=np.int64)
        if seeds is not None:
            seeds = list(seeds)
            if len(seeds) != len(members):
                raise ValueError(f"{len(seeds)} seeds for {len(members)} members")
            for m, s in zip(members.tolist(), seeds):
                if s is not None:
                    self._seed(m, int(s))
        for m in members[~self._seeded[members]].tolist():
            self._seed(m, self.config.run.seed)
        if self.distribution is None:
            self.R[members] = self.geometry.start_oMc[:3, :3]
            self.p[members] = self.geometry.start_oMc[:3, 3]
        elif len(members):
            self._draw_starts(members)
        self.iteration[members] = 1
        self.lost_for[members] = 0
        self.prev_uv[members] = np.nan
        self.prev_visible[members] = False
        self._measure(members, first=True)

    # -- the step ----------------------------------------------------------------------------
    def command(self, twist: np.ndarray, members=None) -> np.ndarray:
        """``ServoEnv.command`` per member: the twist (len(members), 6) applied for ``twist``:
        zero while the last observation shows no feature."""
        members = self._all if members is None else members
        twist = np.asarray(twist, dtype=float)
        seen = self.visible[members].any(axis=1)
        return np.where(seen[:, None], twist, 0.0)

    def step(self, twist: np.ndarray, members=None) -> None:
        """One control period for ``members`` (default all; each must be running): apply
        ``command(twist)`` (twist (len(members), 6) [m/s, rad/s], optical frame) and measure."""
        members = self._all if members is None else np.asarray(members, dtype=np.int64)
        if np.any(self.status[members] != RUNNING):
            raise RuntimeError("a member's episode is over (or not started): reset it first")
        cmd = self.command(twist, members)
        self.prev_uv[members] = self.uv[members]
        self.prev_visible[members] = self.visible[members]
        self.iteration[members] += 1
        finite = np.isfinite(cmd).all(axis=1)
        ok = members[finite]
        if len(ok):
            R, p = batch_free_camera.integrate(self.R[ok], self.p[ok], cmd[finite], self.dt)
            self.R[ok], self.p[ok] = R, p
        measured = finite & (self.iteration[members] <= self.max_iterations)
        unmeasured = members[~measured]
        if len(unmeasured):
            self.uv[unmeasured] = np.nan
            self.visible[unmeasured] = False
            self.depth[unmeasured] = np.nan
            self.error_norm[unmeasured] = np.nan
            self.reward[unmeasured] = np.nan
            self.status[unmeasured] = np.where(finite[~measured], MAX_ITERATIONS, INVALID_COMMAND)
        if measured.any():
            self._measure(members[measured], first=False)

    def _measure(self, members: np.ndarray, first: bool) -> None:
        """ServoEnv._observe for measured observations of ``members``."""
        uv, visible, Z = exact_features(self.R[members], self.p[members], self.points_o, self.intrinsics)
        if self.noise.sigma_px > 0.0:
            uv = uv + self.noise.draw(members)  # NaN rows stay NaN
        if self.depth_mode == "true":
            depth = self.depth_factor * Z
        elif self.depth_mode == "constant":
            depth = np.full(Z.shape, self.depth_factor * self.depth_constant)
        else:
            depth = np.full(Z.shape, np.nan)
        all_visible = visible.all(axis=1)
        d = (uv - self.uv_desired).reshape(len(members), -1)
        enorm = np.where(all_visible, np.sqrt(np.einsum("ij,ij->i", d, d)), np.nan)
        converged = all_visible & (enorm < self.tolerance_px)
        lost_for = np.where(visible.any(axis=1), 0, self.lost_for[members] + 1)
        status = np.where(converged, CONVERGED, np.where(lost_for >= self.lost_budget, TARGET_LOST, RUNNING))
        if first or not self.eq18:
            reward = np.full(len(members), np.nan)
        else:
            reward = self._eq18(self.prev_uv[members], self.prev_visible[members], uv, visible)
        self.uv[members], self.visible[members], self.depth[members] = uv, visible, depth
        self.error_norm[members], self.reward[members] = enorm, reward
        self.lost_for[members], self.status[members] = lost_for, status

    def _cells(self, uv_tracked: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``Grid.cell_of`` per row of (M, 2) finite pixels: (col, row) int arrays."""
        g = self.geometry.grid
        with np.errstate(invalid="ignore"):
            col = np.clip(np.floor(uv_tracked[:, 0] / g.cell_px), 0, g.ncols - 1)
            row = np.clip(np.floor(uv_tracked[:, 1] / g.cell_px), 0, g.nrows - 1)
        return col, row

    def _area_distance(self, col: np.ndarray, row: np.ndarray) -> np.ndarray:
        c0, r0, c1, r1 = self.geometry.area1.bounds
        dc = np.maximum(np.maximum(c0 - col, 0), col - c1)
        dr = np.maximum(np.maximum(r0 - row, 0), row - r1)
        return dc + dr

    def _eq18(self, uv0, vis0, uv1, vis1) -> np.ndarray:
        """Eq 18 on the tracked feature's cell before and after, towards area 1; NaN unless the
        tracked feature is visible in both observations (ServoEnv._reward)."""
        i, rc = self.geometry.tracked_index, self._reward_cfg
        both = vis0[:, i] & vis1[:, i]
        d0, d1 = np.split(self._area_distance(*self._cells(np.concatenate((uv0[:, i], uv1[:, i])))), 2)
        r = np.where(d1 == 0, rc.inside, np.where(d1 < d0, rc.closer, np.where(d1 > d0, rc.farther, rc.same)))
        return np.where(both, r, np.nan)

    # -- views -------------------------------------------------------------------------------
    @property
    def done(self) -> np.ndarray:
        """(N,) bool: the member's episode is over (status not running)."""
        return self.status != RUNNING

    def status_names(self, members=None) -> np.ndarray:
        """(N,) object array of ServoEnv status labels."""
        codes = self.status if members is None else self.status[members]
        return np.array(STATUS_NAMES, dtype=object)[codes]

    def camera_pose(self, members=None) -> np.ndarray:
        """(N, 4, 4) oMc of the members."""
        members = self._all if members is None else members
        M = np.zeros((len(members), 4, 4))
        M[:, :3, :3], M[:, :3, 3], M[:, 3, 3] = self.R[members], self.p[members], 1.0
        return M

    def take(self, members) -> None:
        """Keep only ``members`` (in that order): the batch shrinks to len(members) (a sweep
        drops finished members so that the rest step faster)."""
        members = np.asarray(members, dtype=np.int64)
        for name in ("R", "p", "uv", "visible", "depth", "error_norm", "reward", "status",
                     "iteration", "lost_for", "prev_uv", "prev_visible", "start_attempts", "_seeded"):
            setattr(self, name, getattr(self, name)[members])
        self.noise.take(members)
        self.start_rngs = [self.start_rngs[m] for m in members.tolist()]
        self.num_envs = len(members)
        self._all = np.arange(self.num_envs)


# -- the batched episode loop -------------------------------------------------------------------

@dataclass
class BatchRunResult:
    """One episode per member, as ``run_episode`` would end it: status (N,) labels,
    converged (N,) bool, iterations (N,) (trajectory rows: observations a controller computed
    on), start_oMc and final_oMc (N, 4, 4), final error_norm (N,) [px] (NaN unless every
    point is visible), steps (N,) (environment steps taken)."""

    status: np.ndarray
    converged: np.ndarray
    iterations: np.ndarray
    start_oMc: np.ndarray
    final_oMc: np.ndarray
    error_norm: np.ndarray
    steps: np.ndarray


def run_controller(servo: BatchServo, controller: Callable[[BatchServo, np.ndarray], BatchControl],
                   seeds=None, compact_below: float = 0.5) -> BatchRunResult:
    """Servo every member to the end of its episode: ``run_episode`` for N members at once.

    ``controller(servo, members) -> BatchControl`` computes on the current observations of
    ``members`` (e.g. ``lambda s, m: ibvs.compute(s.uv[m], s.visible[m], s.depth[m])``). The loop
    stops a member as run_episode does: a plant fault or the budget (no row), converged or
    target lost (a last row), or ``no_command`` after ``controller.lost_target_iterations``
    observations in a row without a valid command. Finished members are dropped from the batch
    (``BatchServo.take``) when fewer than ``compact_below`` of it still run; ``servo`` ends
    holding the last members' state.
    """
    N = servo.num_envs
    servo.reset(seeds=seeds)
    start = servo.camera_pose()
    final = start.copy()
    status = np.full(N, RUNNING, dtype=np.int8)
    rows = np.zeros(N, dtype=np.int64)
    steps = np.zeros(N, dtype=np.int64)
    enorm = np.full(N, np.nan)
    idle = np.zeros(N, dtype=np.int64)
    ids = np.arange(N)  # the original index of each member still in the batch
    alive = np.ones(N, dtype=bool)  # in the batch and not finished

    def finish(local: np.ndarray, code) -> None:
        status[ids[local]] = code
        final[ids[local]] = servo.camera_pose(local)
        enorm[ids[local]] = servo.error_norm[local]
        alive[local] = False

    while alive.any():
        live = np.flatnonzero(alive)
        st = servo.status[live]
        rows[ids[live[(st != INVALID_COMMAND) & (st != MAX_ITERATIONS)]]] += 1
        ended = st != RUNNING
        if ended.any():
            finish(live[ended], st[ended])
        go = live[~ended]
        if len(go):
            out = controller(servo, go)
            idle[ids[go]] = np.where(out.valid, 0, idle[ids[go]] + 1)
            stuck = idle[ids[go]] >= servo.lost_budget
            if stuck.any():
                finish(go[stuck], NO_COMMAND)
            move = go[~stuck]
            if len(move):
                servo.step(out.twist[~stuck], move)
                steps[ids[move]] += 1
        n_alive = int(alive.sum())
        if 0 < n_alive < compact_below * len(alive):
            keep = np.flatnonzero(alive)
            servo.take(keep)
            ids, alive = ids[keep], np.ones(n_alive, dtype=bool)
    return BatchRunResult(np.array(STATUS_NAMES, dtype=object)[status], status == CONVERGED, rows,
                          start, final, enorm, steps)
