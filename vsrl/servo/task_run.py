"""One built episode run to its end, summarised, and (optionally) written to a run folder.

The part of a run that the command line (``vsrl.run``) and the Python API (``vsrl.run_task``)
share: the recorder, the closed loop (:func:`vsrl.servo.episode.run_episode`), the checkpoint of
a learning controller, the summary metrics and the run folder's files. What only the command line
does (argv, Ctrl-C handling, the progress bar, exit codes) stays in ``vsrl.run``.

Files written into ``out`` (none when ``out`` is None): config.toml (the resolved config),
trajectory.csv, summary.json, checkpoint.pt (learning controllers), recording.rrd (recording
"save"), figures/ (``figures`` True).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from vsrl.servo.build import Episode
from vsrl.servo.config import TaskConfig, to_toml
from vsrl.servo.episode import EpisodeResult


@dataclass(frozen=True)
class Outcome:
    """What :func:`servo` returns: the loop's result and the summary dict (the content of
    summary.json, before JSON conversion)."""

    result: EpisodeResult
    summary: dict


def write_config(cfg: TaskConfig, out: Path, source: str | None = None) -> None:
    """config.toml: the resolved config, so ``vsrl run out/config.toml`` repeats the run. With
    ``source`` (the task file the config came from), the files it names by relative paths
    (scene.model_file, camera.calibration_file, controller.policy) are written as the absolute
    paths they resolve to, so the copy reruns from any folder."""
    if source is not None:
        from vsrl.servo.env import absolute_paths

        cfg = absolute_paths(cfg, source)
    (out / "config.toml").write_text(to_toml(cfg))


def start_record(env) -> dict:
    """The start the episode actually used (``ServoEnv.start_pose``: the configured pose, or
    the one its start distribution drew at the reset), for summary.json: distribution,
    position [m] and roll/pitch/yaw [deg] in frame o, and the draws it took."""
    xyz, rpy = env.start_xyz_rpy
    return {"start_distribution": env.config.start.distribution,
            "start_xyz_o": [float(x) for x in xyz], "start_rpy_deg_o": [float(x) for x in rpy],
            "start_attempts": int(env.start_attempts)}


def servo(ep: Episode, *, out: Path | None = None, recording: str = "off", figures: bool = False,
          progress=None, should_stop=lambda: False, extra: dict | None = None) -> Outcome:
    """Run ``ep`` from its config's ``run.seed`` to the end of the episode and summarise it.

    Args:
        ep: a built episode (:func:`vsrl.servo.build.build_episode`); not closed here.
        out: the run folder (existing, writable), or None to write nothing at all.
        recording: "off", "save" (recording.rrd in ``out``; needs ``out``) or "spawn" (a
            live viewer).
        figures: write the PNG figures into ``out``/figures (ignored without ``out``).
        progress, should_stop: passed to :func:`vsrl.servo.episode.run_episode`.
        extra: more summary keys (e.g. the command line's resume notes).
    """
    from vsrl import telemetry  # looked up at call time: tests swap telemetry.make_recorder
    from vsrl.servo import checkpoint, registry as controllers
    from vsrl.servo.episode import run_episode

    if recording == "save" and out is None:
        raise ValueError("recording 'save' needs an output folder")
    cfg, env = ep.config, ep.env
    agent = ep.controller.learner
    recorder = telemetry.make_recorder(
        recording, out / "recording.rrd" if recording == "save" else None,
        **({} if recording == "off" else {"jpeg_quality": cfg.run.jpeg_quality,
                                          "image_every": cfg.run.image_every}))
    if recording != "off":  # its setup reads the scene's meshes off the model (~15 ms): not for nothing
        recorder.log_setup(**env.recorder_setup())
    try:
        # With recording off, pass no recorder: the loop then skips the per-iteration arm
        # kinematics and pose products that only the recorder consumes.
        result = run_episode(env, ep.controller, seed=cfg.run.seed,
                             recorder=None if recording == "off" else recorder,
                             progress=progress, should_stop=should_stop)
    finally:
        recorder.close()

    traj = result.trajectory
    ckpt = {}
    if out is not None:
        traj.write_csv(out / "trajectory.csv")
        if agent is not None:
            try:
                checkpoint.save(out / "checkpoint.pt", agent,
                                {"task": cfg.task.name, "seed": cfg.run.seed, "status": result.status,
                                 "iterations": result.iterations})
                ckpt = {"checkpoint": "checkpoint.pt"}
            except OSError as err:  # the summary still gets written and says so
                ckpt = {"checkpoint": None, "checkpoint_error": str(err)}
    summary = telemetry.summarize(
        traj, task=cfg.task.name, controller=controllers.label(cfg), seed=cfg.run.seed,
        status=result.status, converged=result.converged, desired_xyz_o=cfg.desired.position,
        desired_rpy_deg_o=cfg.desired.rpy_deg, wall_time_s=result.wall_time_s,
        extra={"recording": recording,
               "recording_complete": bool(getattr(recorder, "complete", True)) and result.recording_ok,
               "plant": cfg.scene.plant, "feature_source": cfg.features.source,
               **start_record(env),
               "output_dir": None if out is None else str(out), **ep.notes, **(extra or {}),
               **result.learning, **ckpt})
    if out is not None:
        telemetry.write_summary_json(summary, out / "summary.json")
        if figures and len(traj) > 0:
            write_figures(traj, out / "figures", cfg, env)
    return Outcome(result, summary)


def write_figures(traj, folder: Path, cfg: TaskConfig, env) -> None:
    """The run's figures (vsrl.telemetry.plots) into ``folder``, with the task's name, image,
    desired features and pose, areas, clock and tolerance (also for `vsrl ros servo`'s runs)."""
    from vsrl.telemetry.plots import make_figures

    make_figures(traj, folder, image_size=(cfg.scene.width, cfg.scene.height),
                 desired_uv=env.uv_desired, areas_px=env.areas_px(), dt=cfg.scene.control_dt,
                 task=cfg.task.name, desired_xyz_o=cfg.desired.position,
                 desired_rpy_deg_o=cfg.desired.rpy_deg, tolerance_px=cfg.controller.tolerance_px)
