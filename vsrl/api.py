"""The Python API: load a task, run it, or step its environment yourself.

    cfg = vsrl.load_task("tasks/6_3_ibvs.toml", overrides={"controller.max_iterations": 50})
    result = vsrl.run_task(cfg, seed=0)          # nothing written to disk
    result.trajectory["error_norm"]              # (T,) [px]

The same code paths as ``python -m vsrl.run`` (``vsrl.servo.config``, ``vsrl.servo.build``,
``vsrl.servo.task_run``): a task run here and on the command line with the same config and seed
gives the same trajectory.
"""

from __future__ import annotations

import types
import weakref
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import numpy as np

    from vsrl.servo.config import TaskConfig
    from vsrl.servo.env import ServoEnv

#: The file each loaded config came from, by id (dropped when the config is collected): relative
#: paths inside a task (scene.model_file, camera.calibration_file, controller.policy) resolve
#: against the task file's folder, as on the command line.
_SOURCES: dict[int, str] = {}


def _remember(cfg, source: str):
    _SOURCES[id(cfg)] = source
    weakref.finalize(cfg, _SOURCES.pop, id(cfg), None)
    return cfg


def _source(cfg, source: str | None) -> str:
    return source if source is not None else _SOURCES.get(id(cfg), "<config>")


def _toml_literal(key: str, value: Any, source: str) -> str:
    """``value`` as the right-hand side of a TOML line (what ``--set key=value`` takes)."""
    import tomli_w

    from vsrl.servo.config import ConfigError

    if hasattr(value, "tolist"):  # numpy scalars and arrays
        value = value.tolist()
    if isinstance(value, tuple):
        value = list(value)
    try:
        return tomli_w.dumps({"v": value}).split("=", 1)[1].strip()
    except (TypeError, ValueError):
        raise ConfigError("not a TOML value (number, bool, string or array)", source, key,
                          value) from None


def load_task(path: str | Path, overrides: Mapping[str, Any] | None = None) -> "TaskConfig":
    """A validated task config (``vsrl.servo.config.TaskConfig``, frozen) from a TOML file.

    Args:
        path: the task file, e.g. ``"tasks/6_3_ibvs.toml"``.
        overrides: dotted keys to values, applied before validation as ``--set`` does, e.g.
            ``{"controller.max_iterations": 200, "ibvs.lam": 0.1, "run.rerun": "off"}``.
    Raises:
        vsrl.ConfigError: missing file, unknown key, wrong type or out-of-range value; the
            message names the file, the key and the value.
    """
    from vsrl.servo.config import ConfigError, load_text

    source = str(path)
    path = Path(path)
    if not path.is_file():
        from vsrl.servo.task_files import did_you_mean

        raise ConfigError("task config not found" + did_you_mean(path), source)
    items = []
    for key, value in (overrides or {}).items():
        if not isinstance(key, str) or not key.strip(".").strip():
            raise ConfigError("override keys are dotted strings such as 'ibvs.lam'", source, str(key), value)
        items.append(f"{key}={_toml_literal(key, value, source)}")
    try:
        cfg = load_text(path.read_text(), source, items, origin="from overrides")
    except ConfigError as err:
        if err.source != "--set":
            raise
        # apply_overrides names the command line's flag; here the file is the context.
        raise ConfigError(str(err).removeprefix("--set: "), source) from None
    return _remember(cfg, source)


def _with_seed(cfg, seed, source: str):
    from vsrl.servo.config import ConfigError

    if seed is None:
        return cfg
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ConfigError("seed must be a non-negative integer", source, "run.seed", seed)
    if seed == cfg.run.seed:
        return cfg
    return _remember(cfg.model_copy(update={"run": cfg.run.model_copy(update={"seed": seed})}), source)


def _as_config(config, source: str | None):
    if isinstance(config, (str, Path)):
        cfg = load_task(config)
        return cfg, _source(cfg, source)
    return config, _source(config, source)


@dataclass(frozen=True)
class RunResult:
    """One episode of :func:`run_task`.

    Attributes:
        summary: the metrics of summary.json (task, controller, seed, status, converged,
            iterations, final_error_norm_px, error_norm_at_iterations, camera_path_length_m,
            final_position_error_m, final_orientation_error_deg, wall_time_s, ...), JSON-ready
            (non-finite floats as None).
        trajectory: read-only arrays, one row per control iteration (T rows, N points, J
            joints): iteration (T,), t (T,) [s], camera_xyz_o (T, 3) [m] and camera_rpy_deg_o
            (T, 3) [deg] (camera pose in the paper's frame o), twist (T, 6) [m/s, rad/s]
            (commanded, optical frame), q and qd (T, J) [rad, rad/s], uv (T, N, 2) [px],
            visible (T, N), error_norm (T,) [px], step, delta, action (T,) int, state (T, 2),
            reward (T,), controller (T,) str. See ``vsrl.telemetry.Trajectory``.
        out: the run folder, or None if nothing was written.
    """

    summary: Mapping[str, Any]
    trajectory: Mapping[str, "np.ndarray"]
    out: Path | None = None

    @property
    def status(self) -> str:
        """Why the episode ended: "converged", "max_iterations", "target_lost", ..."""
        return self.summary["status"]

    @property
    def converged(self) -> bool:
        return bool(self.summary["converged"])

    @property
    def iterations(self) -> int:
        return int(self.summary["iterations"])


def run_task(config: "TaskConfig | str | Path", seed: int | None = None, out: str | Path | None = None,
             *, source: str | None = None) -> RunResult:
    """Run one episode of a task to its end (converged, iteration budget, target lost, ...).

    Args:
        config: a config from :func:`load_task` (or a task file's path).
        seed: the run seed (default: the config's ``run.seed``, 0 unless set); the same config
            and seed give the same trajectory, bit for bit.
        out: a folder to write the files ``python -m vsrl.run --out`` writes (config.toml,
            trajectory.csv, summary.json, figures/, recording.rrd as ``run.rerun`` says,
            checkpoint.pt for learning controllers). None (default): nothing is written and
            nothing is recorded.
        source: the path relative files in the config resolve against (default: the file
            :func:`load_task` read).
    Raises:
        vsrl.ConfigError: a config the scene cannot satisfy; AssetError, PlantError (model,
        unreachable start).
    """
    import torch

    from vsrl.servo import build, task_run
    from vsrl.telemetry import to_jsonable

    cfg, src = _as_config(config, source)
    cfg = _with_seed(cfg, seed, src)
    out_dir = None if out is None else Path(out)
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
        task_run.write_config(cfg, out_dir, src)
    # One torch thread, as the command line and the sweeps run (torch's pool fights the
    # renderer's threads), restored afterwards.
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        ep = build.build_episode(cfg, src)
        try:
            outcome = task_run.servo(ep, out=out_dir,
                                   recording="off" if out_dir is None else cfg.run.rerun,
                                   figures=out_dir is not None and cfg.run.figures)
        finally:
            ep.close()
    finally:
        torch.set_num_threads(threads)
    arrays = outcome.result.trajectory.arrays()
    for a in arrays.values():
        a.setflags(write=False)
    return RunResult(summary=types.MappingProxyType(to_jsonable(outcome.summary)),
                     trajectory=types.MappingProxyType(arrays), out=out_dir)


def make_env(config: "TaskConfig | str | Path", *, source: str | None = None) -> "ServoEnv":
    """The task's servo environment (``vsrl.servo.env.ServoEnv``), to drive with your own loop:
    ``obs = env.reset(seed=0)``, then ``obs = env.step(twist)`` with a (6,) twist [m/s, rad/s]
    in the camera's optical frame, until ``obs.last``. ``obs.features`` is the
    :class:`vsrl.ServoObservation` a controller takes; ``env.uv_desired`` (N, 2) [px] is s*,
    ``env.Z_desired`` (N,) [m] Z*, ``env.intrinsics_ctrl`` the controller's (miscalibrated)
    camera model. Call
    ``env.close()`` (or use ``with``) to release the renderer."""
    from vsrl.servo.env import ServoEnv

    cfg, src = _as_config(config, source)
    return ServoEnv(cfg, src)


__all__ = ["RunResult", "load_task", "make_env", "run_task"]
