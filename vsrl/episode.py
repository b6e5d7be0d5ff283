"""The closed loop of one episode: observe, extract features, control, step, record.

Plain arrays go to the trajectory and the recorder; the loop never touches files itself.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np

from vsrl.build import Episode
from vsrl.checkpoint import learning_agent
from vsrl.control import ControlOutput, ServoObservation, error_norm
from vsrl.sim import poses
from vsrl.sim.status import Status
from vsrl.telemetry import Trajectory

NO_STATE = (math.nan, math.nan)
_log = logging.getLogger(__name__)


@dataclass
class EpisodeResult:
    status: str
    converged: bool
    iterations: int
    wall_time_s: float
    trajectory: Trajectory
    halts: dict = field(default_factory=dict)
    #: False if the recorder raised mid-run; the loop went on without it.
    recording_ok: bool = True
    #: Learning health of this episode: qnet_skipped_updates (Q-network updates skipped for a
    #: non-finite or exploding loss, weights kept), database_size at the end. Empty for IBVS.
    learning: dict = field(default_factory=dict)


def _info_defaults(out: ControlOutput, enorm: float, controller_kind: str) -> dict:
    """The hybrid reports every field; IBVS alone is the paper's baseline (delta = 0)."""
    info = dict(out.info)
    info.setdefault("controller", controller_kind if out.valid else "none")
    info.setdefault("delta", 0)
    info.setdefault("step", 2)
    info.setdefault("state", None)
    info.setdefault("action", -1)
    info.setdefault("reward", math.nan)
    info.setdefault("q_values", None)
    info.setdefault("done", False)
    info["error_norm"] = enorm
    return info


def run_episode(ep: Episode, *, max_iterations: int, recorder=None, progress=None,
                should_stop=lambda: False) -> EpisodeResult:
    """Run until converged, a stop condition, or `max_iterations` control iterations.

    Statuses: converged, max_iterations, target_lost, singularity_halt, joint_limit_halt,
    invalid_command, physics_error, interrupted.

    Faults end the loop *before* the controller sees the next observation: after a step that
    reports physics_error (MuJoCo has reset its state) the controller never computes, so the
    learner never pays or stores a transition into the reset state. With no feature visible
    the twist is zero; `controller.lost_target_iterations` such iterations in a row end the run
    with target_lost, and any visible feature before that resets the count. A recorder that
    raises is dropped (recording_ok = False) and the loop goes on.
    """
    cfg = ep.config
    env, feats = ep.env, ep.features
    plant = env.task.plant
    nq = env.physics.model.nq
    traj = Trajectory(n_points=len(ep.uv_desired), n_joints=nq)
    kind = cfg.controller.kind
    tolerance = cfg.controller.tolerance_px
    dt = cfg.scene.control_dt

    agent = learning_agent(ep.controller)
    skipped_before = agent.qnet.skipped_updates if agent is not None else 0
    recording_ok = True

    ts = env.reset()
    feats.seed(ts.observation["camera_pose"])
    if hasattr(ep.controller, "reset"):
        ep.controller.reset()
    status, lost_for, converged = "max_iterations", 0, False
    t0 = time.perf_counter()
    k = 0
    try:
        for k in range(1, max_iterations + 1):
            if should_stop():
                status = "interrupted"
                k -= 1
                break
            obs = ts.observation
            oMc = obs["camera_pose"]
            uv, visible, Z_hat, _ = feats.measure(obs["image"], oMc)
            all_visible = bool(np.all(visible))
            enorm = error_norm(uv, ep.uv_desired) if all_visible else math.nan
            out = ep.controller.compute(ServoObservation(uv=uv, visible=visible, depth=Z_hat))
            info = _info_defaults(out, enorm, kind)
            twist = np.asarray(out.twist, dtype=float)
            done = bool(info["done"]) or (all_visible and enorm < tolerance)
            if not visible.any():
                lost_for += 1
                twist = np.zeros(6)
            else:
                lost_for = 0
            if done:
                twist = np.zeros(6)

            xyz, rpy = poses.xyz_rpy_from_pose(oMc)
            state = info["state"] if info["state"] is not None else NO_STATE
            traj.append(iteration=k, t=(k - 1) * dt, camera_xyz_o=xyz, camera_rpy_deg_o=rpy,
                        twist=twist, q=obs["joint_positions"], qd=obs["joint_velocities"], uv=uv,
                        visible=visible, error_norm=enorm, step=int(info["step"]),
                        delta=int(info["delta"]), state=np.asarray(state, dtype=float),
                        action=int(info["action"]), reward=float(info["reward"]),
                        controller=str(info["controller"]))
            if recorder is not None and recording_ok:
                try:
                    recorder.log_iteration(
                        iteration=k, t=(k - 1) * dt, image=obs["image"], uv=uv, visible=visible,
                        wMc=env.task.wMo @ oMc, link_positions_w=plant.link_positions(env.physics),
                        twist=twist, error_norm=enorm, delta=int(info["delta"]),
                        step=int(info["step"]), reward=float(info["reward"]),
                        q_values=info["q_values"])
                except Exception as err:  # noqa: BLE001 - telemetry must never stop the servo
                    recording_ok = False
                    _log.warning("recording failed at iteration %d, continuing without it: %r", k, err)
            if progress is not None:
                progress(k, enorm, info)
            if done:
                status, converged = "converged", True
                break
            if lost_for >= cfg.controller.lost_target_iterations:
                status = "target_lost"
                break
            ts = env.step(twist)
            step_status = Status(int(ts.observation["status"]))
            if step_status != Status.OK:
                # Stop here: this observation may be MuJoCo's reset state (physics_error).
                status = step_status.label
                break
    except KeyboardInterrupt:
        status = "interrupted"
    learning = {}
    if agent is not None:
        learning = {"qnet_skipped_updates": agent.qnet.skipped_updates - skipped_before,
                    "database_size_end": len(agent.database)}
    return EpisodeResult(status=status, converged=converged, iterations=len(traj),
                         wall_time_s=time.perf_counter() - t0, trajectory=traj,
                         recording_ok=recording_ok, learning=learning)
