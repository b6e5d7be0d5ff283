"""Features from rendered pixels against the exact projection of the target points
(issue 3 point 2), on the real scene at many camera poses."""

import numpy as np
import pytest

from vsrl.sim import poses
from vsrl.sim.task import SceneConfig, make_environment
from vsrl.vision import ExactFeatures, Intrinsics, PointTracker, detect_blobs


def random_poses(n, seed):
    rng = np.random.default_rng(seed)
    base = np.array([0.8, -0.6, 0.0])
    for _ in range(n):
        xyz = base + rng.uniform([-0.15, -0.15, -0.5], [0.15, 0.15, 0.05])
        rpy = rng.uniform(-12, 12, size=3)
        yield xyz, rpy


@pytest.mark.parametrize("target,width,height,grey", [("points", 640, 480, False),
                                                        ("blobs", 177, 144, True)])
def test_rendered_centroids_match_exact_projection(target, width, height, grey):
    env = make_environment(SceneConfig(plant="free", target=target, width=width, height=height,
                                       greyscale=grey))
    env.reset()
    wMo = env.physics.paper_world_pose()
    pw = env.physics.target_points_w()
    points_o = (poses.inverse(wMo) @ np.c_[pw, np.ones(len(pw))].T).T[:, :3]
    intr = Intrinsics.from_fovy(45.0, width, height)
    exact = ExactFeatures(points_o, intr)
    worst, seen = 0.0, 0
    for xyz, rpy in random_poses(25, seed=1 if target == "points" else 2):
        env.task.set_start_pose(xyz, rpy)
        obs = env.reset().observation
        uv_true, vis_true, _ = exact.measure(obs["camera_pose"])
        tracker = PointTracker(points_o[:, :2], gate_px=15.0)
        tracker.reset(uv_true)
        centroids, _ = detect_blobs(obs["image"], threshold=60, min_area=3)
        uv, vis = tracker.update(centroids)
        # A blob touching the border is rejected (biased centroid): detected implies visible.
        assert np.all(vis <= vis_true)
        if vis.any():
            worst = max(worst, float(np.abs(uv[vis] - uv_true[vis]).max()))
            seen += int(vis.sum())
    assert seen > 40
    print(f"{target} {width}x{height}: {seen} points, worst centroid error {worst:.3f} px")
    assert worst < 0.5, f"worst centroid error {worst:.3f} px"
