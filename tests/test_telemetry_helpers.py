"""Synthetic episode data shared by the telemetry tests (test_telemetry_plots, test_telemetry_recorder
import it), and tests that the data is what those tests take it to be: a servo that ends on the
desired features inside the image, images like the simulator's, rigid camera poses."""

from __future__ import annotations

import numpy as np
import pytest

W, H = 640, 480
FU = FV = 800.0
U0, V0 = 320.0, 240.0
DESIRED_UV = np.array([[270.0, 190.0], [370.0, 190.0], [370.0, 290.0], [270.0, 290.0]])
AREAS = [("area 1", (260.0, 180.0, 280.0, 200.0)), ("area 2", (240.0, 160.0, 300.0, 220.0))]

_VV, _UU = np.mgrid[0:H, 0:W]


def feature_uv(k: int, n: int) -> np.ndarray:
    """(4, 2) [px]: the four points shrinking from a rotated, offset square onto DESIRED_UV."""
    s = 1.0 - k / max(n - 1, 1)
    angle = 0.6 * s
    c, si = np.cos(angle), np.sin(angle)
    centre = np.array([320.0, 240.0]) + s * np.array([120.0, 80.0])
    rel = (DESIRED_UV - [320.0, 240.0]) * (1.0 + 0.5 * s)
    return centre + rel @ np.array([[c, si], [-si, c]])


def synthetic_image(uv: np.ndarray, k: int) -> np.ndarray:
    """(H, W, 3) uint8 like the simulator's: white background, black discs, a grey arm polygon."""
    img = np.full((H, W, 3), 255, np.uint8)
    # arm: a grey slanted bar entering from the bottom right, moving a little with k
    u_edge = 420 + 40 * np.sin(0.05 * k) + 0.6 * (H - _VV)
    arm = (_UU > u_edge) & (_UU < u_edge + 90) & (_VV > 300)
    img[arm] = (120, 120, 125)
    for u, v in uv:
        disc = (_UU - u) ** 2 + (_VV - v) ** 2 < 14.0**2
        img[disc] = 0
    return img


def link_positions(k: int) -> np.ndarray:
    """(7, 3) [m] a plausible UR5 joint-origin chain."""
    a = 0.01 * k
    return np.array(
        [[0, 0, 0], [0, 0, 0.089], [0.425 * np.cos(a), 0, 0.089 + 0.425 * np.sin(a)],
         [0.6, 0.1, 0.5], [0.6, 0.2, 0.5], [0.6, 0.2, 0.4], [0.6, 0.28, 0.4]]
    )


def wMc(k: int) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = np.diag([1.0, -1.0, -1.0])  # looking down
    m[:3, 3] = [0.6, 0.28 - 0.001 * k, 0.4]
    return m


# -- the data's contract ---------------------------------------------------------------------
N = 100


def test_features_start_off_and_end_exactly_on_the_desired_pixels_inside_the_image():
    uv = np.array([feature_uv(k, N) for k in range(N)])
    err = np.linalg.norm(uv - DESIRED_UV, axis=(1, 2))
    assert err[0] > 300.0 and err[-1] == pytest.approx(0.0, abs=1e-9)
    assert np.all(np.diff(err) < 0)  # the error plot falls monotonically
    margin = 14.0 + 1.0  # a whole disc in the image at every iteration
    assert np.all(uv[..., 0] > margin) and np.all(uv[..., 0] < W - 1 - margin)
    assert np.all(uv[..., 1] > margin) and np.all(uv[..., 1] < H - 1 - margin)
    assert feature_uv(0, 1).shape == (4, 2)  # n = 1 does not divide by zero


def test_areas_are_centred_on_the_tracked_point_and_nested():
    centres = [((u0 + u1) / 2, (v0 + v1) / 2) for _, (u0, v0, u1, v1) in AREAS]
    np.testing.assert_allclose(centres, [DESIRED_UV[0]] * len(AREAS))
    (_, inner), (_, outer) = AREAS
    assert outer[0] < inner[0] < inner[2] < outer[2] and outer[1] < inner[1] < inner[3] < outer[3]
    assert (U0, V0) == (W / 2, H / 2) and FU == FV > 0


@pytest.mark.parametrize("k", [0, 7, N // 2, N - 1])
def test_synthetic_image_has_black_discs_at_the_features_on_white_with_a_grey_arm(k):
    uv = feature_uv(k, N)
    img = synthetic_image(uv, k)
    assert img.shape == (H, W, 3) and img.dtype == np.uint8
    colours = {tuple(c) for c in img.reshape(-1, 3)}
    assert colours == {(255, 255, 255), (0, 0, 0), (120, 120, 125)}
    black = np.all(img == 0, axis=2)
    for u, v in uv:  # the discs do not overlap: each black patch's centroid is its feature
        near = black & ((_UU - u) ** 2 + (_VV - v) ** 2 < 20.0**2)
        assert abs(near.sum() - np.pi * 14.0**2) < 0.03 * np.pi * 14.0**2
        np.testing.assert_allclose([_UU[near].mean(), _VV[near].mean()], [u, v], atol=0.1)
    assert black.sum() == sum(((_UU - u) ** 2 + (_VV - v) ** 2 < 14.0**2).sum() for u, v in uv)


def test_synthetic_image_blobs_are_found_where_the_features_are_once_off_the_arm():
    from vsrl.vision.blobs import detect_blobs

    uv = feature_uv(N - 1, N)
    centroids, _ = detect_blobs(synthetic_image(uv, N - 1))
    assert len(centroids) == 4
    order = [int(np.argmin(np.linalg.norm(centroids - p, axis=1))) for p in uv]
    np.testing.assert_allclose(centroids[order], uv, atol=0.05)
    # at the start two discs lie on the arm, merge with it and are rejected (not whole discs)
    assert len(detect_blobs(synthetic_image(feature_uv(0, N), 0))[0]) == 2


def test_camera_poses_are_rigid_looking_down_and_moving():
    for k in (0, N - 1):
        m = wMc(k)
        R = m[:3, :3]
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
        np.testing.assert_allclose(R[:, 2], [0, 0, -1])  # optical axis points down
        np.testing.assert_array_equal(m[3], [0, 0, 0, 1])
    assert not np.allclose(wMc(0)[:3, 3], wMc(N - 1)[:3, 3])


def test_link_chain_keeps_its_first_link_lengths():
    for k in (0, N - 1):
        p = link_positions(k)
        assert p.shape == (7, 3) and np.all(np.isfinite(p))
        np.testing.assert_array_equal(p[0], 0.0)
        lengths = np.linalg.norm(np.diff(p[:3], axis=0), axis=1)
        np.testing.assert_allclose(lengths, [0.089, 0.425])
    assert not np.allclose(link_positions(0), link_positions(N - 1))
