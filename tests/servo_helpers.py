"""Running a configured episode from tests, without the CLI's files."""

from vsrl.build import build_episode
from vsrl.config import load_text
from vsrl.episode import run_episode
from vsrl.sim import poses


def run(ep, max_iterations=None, **kwargs):
    """Run a built episode (``vsrl.build.Episode``) through the one loop, with an optional
    lower iteration budget."""
    if max_iterations is not None:
        ep.env.max_iterations = max_iterations
    return run_episode(ep.env, ep.controller, seed=ep.config.run.seed, **kwargs)


def run_config(text: str = "", overrides=(), max_iterations=None):
    extra = [] if max_iterations is None else [f"controller.max_iterations={max_iterations}"]
    cfg = load_text(text, "<test>", list(overrides) + extra + ['run.rerun="off"'])
    ep = build_episode(cfg)
    try:
        result = run_episode(ep.env, ep.controller, seed=cfg.run.seed)
    finally:
        ep.close()
    arrays = result.trajectory.arrays()
    final = poses.pose_from_xyz_rpy(arrays["camera_xyz_o"][-1], arrays["camera_rpy_deg_o"][-1])
    desired = poses.pose_from_xyz_rpy(cfg.desired.position, cfg.desired.rpy_deg)
    dp, dr = poses.pose_error(final, desired)
    return result, arrays, dp, dr
