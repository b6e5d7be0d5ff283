"""The exact-image model behind docs/bench/centroid_accuracy.md (vsrl.experiments.centroid_accuracy),
without rendering: a flat disc facing the camera is imaged about its centre's projection, the
side wall of a disc standing off the axis pulls its centroid towards the image centre, and the
distorted-blob effect grows with the blob's radius squared and its distance from the centre."""

import numpy as np

from vsrl.experiments.centroid_accuracy import _polygon_centroid, exact_centroids, synthetic
from vsrl.vision.camera import Intrinsics
from vsrl.vision.lens import Distortion

K = Intrinsics.from_fovy(45.0, 640, 480)
STRONG = Distortion(-0.25, 0.08)


def discs(z=0.5, height=0.0005):
    """Four discs of radius 1.5 cm on a plate facing the camera at the origin, 10 cm off-axis."""
    centres = np.array([[-0.1, -0.1, z], [0.1, -0.1, z], [0.1, 0.1, z], [-0.1, 0.1, z]])
    axes = np.tile(np.array([[1.0, 0, 0], [0, 1.0, 0]]), (4, 1, 1))
    return centres, axes, np.full(4, 0.015), np.tile([0.0, 0.0, height], (4, 1))


def test_polygon_centroid_of_a_square():
    sq = np.array([[1.0, 1.0], [3.0, 1.0], [3.0, 5.0], [1.0, 5.0]])
    np.testing.assert_allclose(_polygon_centroid(sq), [2.0, 3.0])


def test_a_flat_disc_facing_the_camera_is_imaged_about_its_centre():
    d = discs()
    ideal = K.project(d[0])
    np.testing.assert_allclose(exact_centroids(np.eye(4), d, K, None, side=False), ideal, atol=1e-9)
    # Its side wall (0.5 mm, seen from the optical axis' side) moves the centroid inwards, by
    # a little less than half the wall's image width f rho h / Z^2 (the bottom rim is smaller).
    shift = exact_centroids(np.eye(4), d, K, None) - ideal
    radial = (ideal - [K.u0, K.v0]) / np.linalg.norm(ideal - [K.u0, K.v0], axis=1, keepdims=True)
    inward = -(shift * radial).sum(axis=1)
    half_wall = 0.5 * K.fu * (0.1 * np.sqrt(2)) * 0.0005 / 0.5 ** 2
    assert np.all((0.75 * half_wall < inward) & (inward < half_wall)), (inward, half_wall)


def test_the_distorted_blob_effect_grows_with_radius_squared_and_distance():
    small, big = synthetic(STRONG, 7.0), synthetic(STRONG, 14.0)
    for (r, m_small, _), (_, m_big, _) in zip(small, big):
        assert 3.6 < m_big / m_small < 4.4, r
    assert [m for _, m, _ in big] == sorted(m for _, m, _ in big)
    assert all(x < 1e-9 for _, _, x in synthetic(Distortion(), 14.0))
