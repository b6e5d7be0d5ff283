"""The closed loop of one episode: a controller servoing a :class:`vsrl.servo.env.ServoEnv`.

The one loop the CLI, the sweeps, the report, the benchmarks and the tests run. Plain arrays
go to the trajectory and the recorder; the loop never touches files itself.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np

from vsrl.control import Controller
from vsrl.servo.env import ServoEnv, ServoStep
from vsrl.sim import poses
from vsrl.telemetry import Trajectory

NO_STATE = (math.nan, math.nan)
#: The controller gave no command (``ControlOutput.valid`` False, e.g. IBVS on fewer than three
#: points) for ``controller.lost_target_iterations`` iterations in a row while the target was
#: still in view: the camera stood still all that time and nothing it does will change.
NO_COMMAND = "no_command"
_log = logging.getLogger(__name__)


@dataclass
class EpisodeResult:
    status: str
    converged: bool
    iterations: int
    wall_time_s: float
    trajectory: Trajectory
    #: False if the recorder raised mid-run; the loop went on without it.
    recording_ok: bool = True
    #: Learning health of this episode: qnet_skipped_updates (Q-network updates skipped for a
    #: non-finite or exploding loss, weights kept), database_size_end. Empty for IBVS.
    learning: dict = field(default_factory=dict)


def run_episode(env: ServoEnv, controller: Controller, *, seed: int | None = None, recorder=None,
                progress=None, should_stop=lambda: False) -> EpisodeResult:
    """Servo until the environment ends the episode (``ServoStep.status``) or ``should_stop()``.

    Each iteration k: the controller computes on observation k, the row (observation,
    applied twist, controller info) is recorded, and the environment steps. An observation
    that ends the episode by convergence or a lost target is still computed on and recorded
    (with a zero twist); one that follows a plant fault or exceeds the budget is not.
    Statuses: those of ``vsrl.servo.env`` plus "interrupted" (``should_stop()`` or Ctrl-C) and
    :data:`NO_COMMAND` (checked after the environment's own endings, so a target out of view
    still ends "target_lost").
    ``progress(k, error_norm, info)`` is called after each row; a recorder that raises is
    dropped (recording_ok = False) and the loop goes on.
    """
    traj = Trajectory(n_points=len(env.uv_desired), n_joints=env.n_joints)
    dt = env.config.scene.control_dt
    learner = controller.learner
    skipped_before = learner.qnet.skipped_updates if learner is not None else 0
    recording_ok = True
    idle_budget = env.config.controller.lost_target_iterations
    idle_for = 0
    obs = env.reset(seed=seed)
    controller.reset()
    status = obs.status
    t0 = time.perf_counter()
    try:
        while True:
            if not obs.actionable:
                status = obs.status
                break
            if should_stop():
                status = "interrupted"
                break
            out = controller.compute(obs.features)
            twist = env.command(out.twist)
            k = obs.iteration
            info = out.info
            xyz, rpy = poses.xyz_rpy_from_pose(obs.camera_pose)
            traj.append(iteration=k, t=(k - 1) * dt, camera_xyz_o=xyz, camera_rpy_deg_o=rpy, twist=twist, q=obs.joint_positions, qd=obs.joint_velocities,
                        uv=obs.features.uv, visible=obs.features.visible, error_norm=obs.error_norm,
                        step=info.step, delta=info.delta,
                        state=np.asarray(info.state if info.state is not None else NO_STATE, dtype=float),
                        action=info.action, reward=float(info.reward), controller=info.controller)
            if recorder is not None and recording_ok:
                recording_ok = _record(recorder, env, obs, twist, info, dt)
            if progress is not None:
                progress(k, obs.error_norm, info)
            if obs.last:
                status = obs.status
                break
            idle_for = 0 if out.valid else idle_for + 1
            if idle_for >= idle_budget:
                status = NO_COMMAND
                break
            obs = env.step(twist)
    except KeyboardInterrupt:
        status = "interrupted"
    learning = {}
    if learner is not None:
        learning = {"qnet_skipped_updates": learner.qnet.skipped_updates - skipped_before,
                    "database_size_end": len(learner.database)}
    return EpisodeResult(status=status, converged=status == "converged", iterations=len(traj),
                         wall_time_s=time.perf_counter() - t0, trajectory=traj,
                         recording_ok=recording_ok, learning=learning)


def _record(recorder, env: ServoEnv, obs: ServoStep, twist: np.ndarray, info, dt: float) -> bool:
    k = obs.iteration
    try:
        recorder.log_iteration(
            iteration=k, t=(k - 1) * dt, image=obs.image, uv=obs.features.uv,
            visible=obs.features.visible, wMc=env.world_camera_pose(obs),
            body_poses_w=env.body_poses(), twist=twist, error_norm=obs.error_norm,
            delta=info.delta, step=info.step, reward=float(info.reward), q_values=info.q_values)
        return True
    except Exception as err:  # noqa: BLE001 - telemetry must never stop the servo
        _log.warning("recording failed at iteration %d, continuing without it: %r", k, err)
        return False
