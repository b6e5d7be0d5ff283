"""End-of-episode metrics (paper Table 3 checkpoints, path length, final pose error) and their output."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from ._rotation import geodesic_angle_deg, rpy_deg_to_matrix
from .trajectory import Trajectory

#: Iterations at which the paper's Table 3 reports the error norm.
TABLE3_ITERATIONS = (1, 10, 50, 100, 150, 200, 350, 400, 500, 600)

_NAN = float("nan")


def summarize(
    traj: Trajectory,
    *,
    task: str,
    controller: str,
    seed: int,
    status: str,
    converged: bool,
    desired_xyz_o,
    desired_rpy_deg_o,
    wall_time_s: float,
    extra: dict | None = None,
) -> dict:
    """Scalar metrics of one episode as a flat-ish dict (JSON-ready after `to_jsonable`).

    desired_xyz_o (3,) [m] and desired_rpy_deg_o (3,) [deg] are the target camera pose in frame o.
    error_norm_at_iterations maps each Table 3 iteration present in `traj` to the error norm [px]
    logged at that iteration number. Metrics of an empty trajectory are NaN.
    """
    a = traj.arrays()
    n = len(traj)
    xyz, rpy = a["camera_xyz_o"], a["camera_rpy_deg_o"]
    err = a["error_norm"]
    iteration_to_row = {int(it): i for i, it in enumerate(a["iteration"])}
    n_visible = a["visible"].sum(axis=1) if n else np.zeros(0, dtype=int)
    twist = a["twist"]

    out = {
        "task": task,
        "controller": controller,
        "seed": int(seed),
        "status": status,
        "converged": bool(converged),
        "iterations": n,
        "final_error_norm_px": float(err[-1]) if n else _NAN,
        "error_norm_at_iterations": {
            k: float(err[iteration_to_row[k]]) for k in TABLE3_ITERATIONS if k in iteration_to_row
        },
        "rl_active_fraction": float(a["delta"].mean()) if n else _NAN,
        "step1_end_iteration": _first_iteration(a["iteration"], a["step"] == 2),
        "iterations_with_lost_features": int((n_visible < traj.n_points).sum()),
        "min_visible_features": int(n_visible.min()) if n else -1,
        "camera_path_length_m": float(np.linalg.norm(np.diff(xyz, axis=0), axis=1).sum()) if n else _NAN,
        "final_position_error_m": (
            float(np.linalg.norm(xyz[-1] - np.asarray(desired_xyz_o, dtype=float))) if n else _NAN
        ),
        "final_orientation_error_deg": (
            geodesic_angle_deg(rpy_deg_to_matrix(rpy[-1]), rpy_deg_to_matrix(desired_rpy_deg_o)) if n else _NAN
        ),
        "max_linear_speed_mps": float(np.linalg.norm(twist[:, :3], axis=1).max()) if n else _NAN,
        "max_angular_speed_degps": float(np.rad2deg(np.linalg.norm(twist[:, 3:], axis=1).max())) if n else _NAN,
        "wall_time_s": float(wall_time_s),
        "iterations_per_second": n / wall_time_s if wall_time_s > 0 else _NAN,
    }
    if extra:
        out.update(extra)
    return out


def _first_iteration(iterations: np.ndarray, mask: np.ndarray) -> int | None:
    idx = np.flatnonzero(mask)
    return int(iterations[idx[0]]) if len(idx) else None


def to_jsonable(value):
    """Recursively turn numpy types into Python ones and non-finite floats into None."""
    if isinstance(value, dict):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return to_jsonable(value.tolist())
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, (np.bool_, bool)):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, (np.floating, float)):
        value = float(value)
        return value if math.isfinite(value) else None
    return value


def write_summary_json(summary: dict, path: str | Path) -> Path:
    """Write `summary` as indented JSON; NaN/inf become null (strict JSON, readable by any parser)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(to_jsonable(summary), indent=2, allow_nan=False) + "\n")
    return path


def format_summary_table(summary: dict, two_step: bool = True) -> str:
    """A short aligned text table for the terminal at the end of a run.

    ``two_step``: the controller switches between an RL step and IBVS (the hybrid), so the
    RL-active fraction and where step 1 ended mean something; other controllers show
    neither (a policy run shows its policy file instead, when the summary names one)."""
    policy = summary.get("policy")
    rows = [
        ("task", summary.get("task")),
        ("controller", summary.get("controller")),
        *([("policy", f"{policy} ({summary.get('policy_algorithm')})")] if policy else []),
        ("seed", summary.get("seed")),
        ("status", summary.get("status")),  # "converged" or why the run ended
        ("iterations", summary.get("iterations")),
        ("final error norm", _fmt(summary.get("final_error_norm_px"), "px")),
        ("final position error", _fmt(summary.get("final_position_error_m"), "m", ".4f")),
        ("final orientation error", _fmt(summary.get("final_orientation_error_deg"), "deg", ".3f")),
        ("camera path length", _fmt(summary.get("camera_path_length_m"), "m", ".4f")),
        *([("RL active fraction", _fmt(summary.get("rl_active_fraction"), "", ".3f")),
           ("step 1 ended at iteration", summary.get("step1_end_iteration"))] if two_step else []),
        ("iterations with lost features", summary.get("iterations_with_lost_features")),
        ("min visible features", summary.get("min_visible_features")),
        ("wall time", _fmt(summary.get("wall_time_s"), "s", ".2f")),
        ("iterations per second", _fmt(summary.get("iterations_per_second"), "it/s", ".1f")),
    ]
    width = max(len(k) for k, _ in rows)
    lines = [f"{k:<{width}}  {v}" for k, v in rows]
    checkpoints = summary.get("error_norm_at_iterations") or {}
    if checkpoints:
        its = "  ".join(f"{int(k):>7d}" for k in checkpoints)
        vals = "  ".join(f"{v:>7.2f}" for v in checkpoints.values())
        lines += ["", f"{'iteration':<{width}}  {its}", f"{'error norm [px]':<{width}}  {vals}"]
    return "\n".join(lines)


def _fmt(value, unit: str, spec: str = ".2f") -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "n/a"
    return f"{value:{spec}} {unit}".rstrip()
