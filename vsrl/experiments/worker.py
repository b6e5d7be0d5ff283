"""One point = one episode, run in a worker process (local pool or Ray task).

The worker gets the task file's text (so a remote Ray node needs no copy of it), runs with
rerun off, no figures and the training pass in the loop, and always returns a record: an
exception becomes status "error" with its message, never a crashed sweep. A study may ask
for per-iteration curves of the trajectory in the record (job key "curves", e.g. Table 3's
"error_norm" [px], shape (T,), NaN written as null).

Stopping: a local pool hands every worker one shared event (`init_local_worker`); each
episode checks it once per iteration, so a Ctrl-C or SIGTERM in the parent ends the running
episodes at their next iteration (status "interrupted", not stored) instead of landing a
KeyboardInterrupt anywhere in a worker (e.g. mid-build).
"""

from __future__ import annotations

import datetime as _dt
import os
import platform
import signal
import time
import traceback

METRICS = ("iterations", "final_error_norm_px", "iterations_with_lost_features",
           "min_visible_features", "camera_path_length_m", "final_position_error_m",
           "final_orientation_error_deg", "rl_active_fraction", "step1_end_iteration")


#: Overrides every sweep episode runs with; they change how an episode runs, not its numbers, so
#: they are not part of a point's id. A sweep keeps every core busy with one episode each, so
#: the training pass gains nothing on a thread of its own and loses the hand-over and the
#: contention for the interpreter lock (tests/test_background_work.py: same run either way).
RUN_OVERRIDES = ('run.rerun="off"', "run.figures=false", "rl.background_training=false")

_STOP = None  # the parent's stop event in a local pool worker (`init_local_worker`)
_COMMIT = None  # the code this process imported (`code_commit`)


def init_process() -> None:
    """Per-process set-up: one torch thread (torch's pool fights the llvmpipe renderer's
    threads) and the rehearsal memory (points that share a seed and a start share
    their warm start, `vsrl.control.rehearsal.remember_rehearsals`). EGL rendering is chosen by
    ``vsrl.sim`` on import."""
    import torch

    from vsrl.control import rehearsal

    torch.set_num_threads(1)
    if not rehearsal.remembering():
        rehearsal.remember_rehearsals()


def init_local_worker(stop_event) -> None:
    """Initializer of a local pool process: `init_process`, SIGINT ignored (the parent
    catches it and sets `stop_event`, see the module docstring) and the event kept."""
    global _STOP
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    init_process()
    _STOP = stop_event


def should_stop() -> bool:
    return _STOP is not None and _STOP.is_set()


def code_commit() -> str:
    """The git commit of the code this process runs, read once: the modules an episode uses
    are imported at its first episode, so later commits do not change what it runs."""
    global _COMMIT
    if _COMMIT is None:
        from vsrl.util.provenance import git_commit

        _COMMIT = git_commit()
    return _COMMIT


def base_record(job: dict, **fields) -> dict:
    """The part of a record that names its point: id, labels, task. The overrides are left
    out: the sweep file expands the labels into them again (`vsrl.experiments.spec`), and at ~12
    per point they would be most of a results file."""
    return {"id": job["id"], "labels": job["labels"], "task": job["task"], **fields}


def failed_record(job: dict, what: str, exc: BaseException) -> dict:
    """Record of a point whose worker or task died before returning one."""
    return base_record(job, status="error", converged=False, error=f"{what}: {type(exc).__name__}: {exc}")


def run_point(job: dict) -> dict:
    """job: id, labels, task (path as written), task_text, overrides (list of key=value),
    optionally curves (names of trajectory arrays to keep) and summary_keys (more keys of the
    summary to keep). Returns a JSON-ready record (see
    `METRICS`) with status, converged, wall_time_s and the git commit the worker runs."""
    init_process()
    record = base_record(job, host=platform.node(), pid=os.getpid(), git_commit=code_commit())
    t0 = time.perf_counter()
    if should_stop():  # queued before the stop: do not spend a build on it
        return {**record, "status": "interrupted", "converged": False}
    try:
        from vsrl.servo import task_run
        from vsrl.servo.build import build_episode
        from vsrl.servo.config import load_text
        from vsrl.telemetry import to_jsonable

        cfg = load_text(job["task_text"], job["task"],
                        list(job["overrides"]) + list(RUN_OVERRIDES))
        from vsrl.servo import registry as controllers

        record.update(controller=controllers.label(cfg), seed=cfg.run.seed)
        ep = build_episode(cfg, job["task"])
        try:  # the command line's run, with nothing written or recorded
            outcome = task_run.servo(ep, should_stop=should_stop)
        finally:
            ep.close()
        result, s = outcome.result, outcome.summary
        record.update(status=result.status, converged=bool(result.converged), error="",
                      **{k: to_jsonable(s.get(k)) for k in METRICS})
        # A study may ask for more of the summary (e.g. the controller bench: the start the
        # episode drew, start_xyz_o / start_rpy_deg_o / start_attempts).
        record.update({k: to_jsonable(s.get(k)) for k in job.get("summary_keys", ())})
        if job.get("curves"):
            arrays = result.trajectory.arrays()
            record.update({name: to_jsonable(arrays[name]) for name in job["curves"]})
    except Exception as exc:  # noqa: BLE001 - a failing point is recorded, the sweep goes on
        record.update(status="error", converged=False,
                      error=f"{type(exc).__name__}: {exc}",
                      traceback=traceback.format_exc(limit=5))
    record["wall_time_s"] = time.perf_counter() - t0
    record["finished_at"] = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    return record
