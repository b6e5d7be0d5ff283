"""Interaction matrices against finite differences of the projection (Eqs 7-12)."""

import numpy as np
import pytest
from scipy.linalg import expm

from vsrl.vision import (Intrinsics, estimate_interaction_matrix, interaction_matrix,
                         pixel_interaction_matrix)

CAM = Intrinsics.from_fovy(50.0, 640, 480).with_errors(1.05, 0.95, 1.1, 0.9)


def twist_matrix(v):
    vx, vy, vz, wx, wy, wz = v
    return np.array([[0, -wz, wy, vx], [wz, 0, -wx, vy], [-wy, wx, 0, vz], [0, 0, 0, 0]])


def points_after_motion(P_c, v, t):
    """Points (fixed in the world) in the camera frame after moving with twist v for t s.

    The camera's pose in its initial frame is exp(t [v]) (body twist), so the points'
    coordinates become exp(t [v])^-1 P.
    """
    cM = expm(t * twist_matrix(v))
    R, p = cM[:3, :3], cM[:3, 3]
    return (P_c - p) @ R  # R^T (P - p), row-wise


def random_scene(seed, n=7):
    rng = np.random.default_rng(seed)
    Z = rng.uniform(0.3, 3.0, n)
    xy = rng.uniform(-0.6, 0.6, (n, 2))
    return np.column_stack([xy * Z[:, None], Z]), rng.normal(size=6)


def fd_jacobian(f, P, v, h=1e-6):
    return (f(points_after_motion(P, v, h)) - f(points_after_motion(P, v, -h))).reshape(-1) / (2 * h)


@pytest.mark.parametrize("seed", range(10))
def test_normalised_matches_finite_differences(seed):
    P, v = random_scene(seed)
    normalise = lambda Q: Q[:, :2] / Q[:, 2:]
    L = interaction_matrix(normalise(P), P[:, 2])
    assert L.shape == (2 * len(P), 6)
    np.testing.assert_allclose(L @ v, fd_jacobian(normalise, P, v), rtol=1e-6, atol=1e-7)


@pytest.mark.parametrize("seed", range(10))
def test_pixel_matches_finite_differences(seed):
    P, v = random_scene(seed)
    L = pixel_interaction_matrix(CAM.project(P), P[:, 2], CAM)
    np.testing.assert_allclose(L @ v, fd_jacobian(CAM.project, P, v), rtol=1e-6, atol=1e-4)


def test_each_column_separately():
    # Column by column, so a sign error in one column cannot hide behind another.
    P, _ = random_scene(42, n=3)
    L = pixel_interaction_matrix(CAM.project(P), P[:, 2], CAM)
    for k in range(6):
        e = np.zeros(6)
        e[k] = 1.0
        np.testing.assert_allclose(L[:, k], fd_jacobian(CAM.project, P, e), rtol=1e-6, atol=1e-4)


def test_known_values_and_row_order():
    L = interaction_matrix(np.array([[0.0, 0.0], [0.1, -0.2]]), np.array([2.0, 0.5]))
    np.testing.assert_allclose(L[0], [-0.5, 0, 0, 0, -1, 0])
    np.testing.assert_allclose(L[1], [0, -0.5, 0, 1, 0, 0])
    np.testing.assert_allclose(L[2], [-2, 0, 0.2, -0.02, -1.01, -0.2])
    np.testing.assert_allclose(L[3], [0, -2, -0.4, 1.04, 0.02, -0.1])


def test_nan_rows_propagate_only_locally():
    uv = np.array([[100.0, 200.0], [np.nan, np.nan], [300.0, 100.0]])
    L = pixel_interaction_matrix(uv, np.array([1.0, 1.0, np.nan]), CAM)
    assert np.all(np.isfinite(L[:2])) and np.all(np.isnan(L[2:]))


def test_modes():
    P, _ = random_scene(3, n=4)
    P_star, _ = random_scene(4, n=4)
    uv, Z, uv_s, Z_s = CAM.project(P), P[:, 2], CAM.project(P_star), P_star[:, 2]
    L = pixel_interaction_matrix(uv, Z, CAM)
    L_s = pixel_interaction_matrix(uv_s, Z_s, CAM)
    np.testing.assert_array_equal(estimate_interaction_matrix("current", uv, Z, None, None, CAM), L)
    np.testing.assert_array_equal(estimate_interaction_matrix("desired", None, None, uv_s, Z_s, CAM), L_s)
    np.testing.assert_allclose(estimate_interaction_matrix("mean", uv, Z, uv_s, Z_s, CAM), 0.5 * (L + L_s))
    assert not np.allclose(L, L_s)


def test_bad_inputs():
    with pytest.raises(ValueError, match="mode"):
        estimate_interaction_matrix("average", np.zeros((1, 2)), np.ones(1), None, None, CAM)
    with pytest.raises(ValueError, match="shape"):
        interaction_matrix(np.zeros((3, 2)), np.ones(2))
    with pytest.raises(ValueError, match="shape"):
        interaction_matrix(np.zeros((3, 3)), np.ones(3))
    with pytest.raises(ValueError, match="positive"):
        interaction_matrix(np.zeros((2, 2)), np.array([1.0, -1.0]))
    with pytest.raises(ValueError, match="size"):
        estimate_interaction_matrix("mean", np.zeros((2, 2)), np.ones(2), np.zeros((3, 2)), np.ones(3), CAM)
