"""Pixel pipeline against the exact feature source: render -> detect -> track."""

import numpy as np
from scipy.spatial.transform import Rotation

from test_vision_features import render_discs
from vsrl.vision import ExactFeatures, Intrinsics, PointTracker, detect_blobs

CAM = Intrinsics.from_fovy(45.0, 320, 240)  # small: the 16x supersampled render is costly
POINTS_O = np.array([[-0.05, -0.05, 0.0], [0.05, -0.05, 0.0], [0.05, 0.05, 0.0], [-0.05, 0.05, 0.0]])
RADIUS_M = 0.008


def test_rendered_features_follow_exact_ones_along_a_camera_path():
    exact = ExactFeatures(POINTS_O, CAM, margin_px=8.0)
    tracker = PointTracker(POINTS_O[:, :2], gate_px=10.0)
    n = 60
    worst, counts = 0.0, set()
    for k in range(n):
        t = k / (n - 1)
        oMc = np.eye(4)
        # Pan so that points 0 and 3 leave the view on the left and come back.
        oMc[:3, :3] = Rotation.from_euler("y", -18 * np.sin(np.pi * t), degrees=True).as_matrix()
        oMc[:3, 3] = [0.0, 0.0, -0.4 - 0.1 * t]
        uv, vis, Z = exact.measure(oMc)
        if k == 0:
            tracker.reset(uv)
        radii = CAM.fu * RADIUS_M / Z[vis]
        img = render_discs(CAM.width, CAM.height, uv[vis], radii, rgb=True)
        uv_px, vis_px = tracker.update(detect_blobs(img)[0])
        np.testing.assert_array_equal(vis_px, vis)
        counts.add(int(vis.sum()))
        worst = max(worst, np.abs(uv_px[vis] - uv[vis]).max(initial=0.0))
    assert worst < 0.05
    assert min(counts) <= 2 and max(counts) == 4
