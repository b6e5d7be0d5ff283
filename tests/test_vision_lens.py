"""Brown-Conrady lens model, distortion maps and calibration files (vsrl.vision.lens)."""

import json

import cv2
import numpy as np
import pytest

from vsrl.util.checks import SettingError
from vsrl.vision.blobs import detect_blobs
from vsrl.vision.camera import Intrinsics
from vsrl.vision.lens import Distortion, DistortionMaps, load_calibration

K = Intrinsics.from_fovy(45.0, 640, 480)
BARREL = Distortion(k1=-0.12, k2=0.03, p1=0.001, p2=-0.0008, k3=0.0)
PINCUSHION = Distortion(k1=0.08, k2=0.0, p1=0.0, p2=0.0, k3=0.0)


@pytest.mark.parametrize("lens", [BARREL, PINCUSHION])
def test_distortion_matches_opencv_projection_and_undistort_inverts_it(lens):
    rng = np.random.default_rng(0)
    P = np.column_stack((rng.uniform(-0.3, 0.3, 50), rng.uniform(-0.2, 0.2, 50), rng.uniform(0.5, 1.0, 50)))
    uv_cv, _ = cv2.projectPoints(P, np.zeros(3), np.zeros(3), K.K, lens.coefficients)
    uv_ideal = K.project(P)
    uv_d = lens.distort_pixels(uv_ideal, K)
    assert np.max(np.abs(uv_d - uv_cv.reshape(-1, 2))) < 1e-9
    assert np.max(np.abs(lens.undistort_pixels(uv_d, K) - uv_ideal)) < 1e-6


def test_undistort_keeps_nan_rows_and_identity_is_exact():
    uv = np.array([[10.0, 20.0], [np.nan, np.nan]])
    out = BARREL.undistort_pixels(uv, K)
    assert np.isnan(out[1]).all() and np.isfinite(out[0]).all()
    assert np.array_equal(Distortion().undistort_pixels(uv[:1], K), uv[:1])


def test_a_folding_lens_is_rejected_and_a_mild_one_accepted():
    BARREL.check_folds(K)
    PINCUSHION.check_folds(K)
    with pytest.raises(SettingError, match="must not fold the image"):
        Distortion(k1=-0.5).check_folds(K)
    with pytest.raises(SettingError, match="finite"):
        Distortion(k1=float("nan"))


def _disc_image(centres, radius=9.0, size=(480, 640)):
    """White image with anti-aliased black discs (16x supersampled), uint8."""
    s = 4
    big = np.full((size[0] * s, size[1] * s), 255, np.uint8)
    for u, v in centres:
        cv2.circle(big, (int(round((u + 0.5) * s - 0.5)), int(round((v + 0.5) * s - 0.5))),
                   int(radius * s), 0, -1, lineType=cv2.LINE_8)
    return cv2.resize(big, (size[1], size[0]), interpolation=cv2.INTER_AREA)


def test_undistorting_the_distorted_images_centroids_gives_the_ideal_projection():
    """Issue 15.1: within 0.2 px. The lens is applied to the pixels (maps), the centroids come from
    the project's blob detector, and undistortPoints brings them back."""
    ideal_uv = np.array([[120.0, 90.0], [520.0, 100.0], [110.0, 400.0], [530.0, 390.0], [320.0, 240.0]])
    # Small discs at the true distorted positions would be ellipses; what matters is that the
    # distorted image's blob centroids map back to the ideal centres.
    img = _disc_image(ideal_uv, radius=6.0)
    distorted = DistortionMaps(K, BARREL).apply(img)
    found, _ = detect_blobs(distorted)
    assert len(found) == len(ideal_uv)
    back = BARREL.undistort_pixels(found, K)
    err = np.min(np.linalg.norm(back[:, None, :] - ideal_uv[None, :, :], axis=2), axis=0)
    assert np.max(err) < 0.2, err
    # Without undistorting, the corner blobs are several pixels off: the test can fail.
    raw = np.min(np.linalg.norm(found[:, None, :] - ideal_uv[None, :, :], axis=2), axis=0)
    assert np.max(raw) > 5.0


def test_maps_keep_shape_and_dtype_for_rgb_and_grey():
    maps = DistortionMaps(K, PINCUSHION)
    rgb = np.zeros((480, 640, 3), np.uint8)
    assert maps.apply(rgb).shape == rgb.shape and maps.apply(rgb[:, :, 0]).dtype == np.uint8


def test_calibration_files_in_opencv_yaml_and_json(tmp_path):
    Kmat = np.array([[600.0, 0, 321.5], [0, 590.0, 238.0], [0, 0, 1]])
    dist = np.array([[-0.1, 0.02, 0.001, -0.002, 0.0]])
    yml = tmp_path / "cam.yaml"
    fs = cv2.FileStorage(str(yml), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", 640)
    fs.write("image_height", 480)
    fs.write("camera_matrix", Kmat)
    fs.write("distortion_coefficients", dist)
    fs.release()
    intr, lens = load_calibration(yml)
    assert (intr.fu, intr.fv, intr.u0, intr.v0, intr.width, intr.height) == (600.0, 590.0, 321.5, 238.0, 640, 480)
    assert np.allclose(lens.coefficients, dist.ravel())
    js = tmp_path / "cam.json"
    js.write_text(json.dumps({"image_width": 640, "image_height": 480,
                              "camera_matrix": {"rows": 3, "cols": 3, "data": Kmat.ravel().tolist()},
                              "distortion_coefficients": dist.ravel()[:4].tolist()}))
    intr2, lens2 = load_calibration(js)
    assert intr2 == intr and lens2.k3 == 0.0 and lens2.k1 == -0.1


@pytest.mark.parametrize("content, message", [
    ({"image_width": 640, "camera_matrix": np.eye(3).tolist(), "distortion_coefficients": [0, 0, 0, 0]},
     "image_height"),
    ({"image_width": 640, "image_height": 480, "camera_matrix": [[1, 0], [0, 1]],
      "distortion_coefficients": [0, 0, 0, 0]}, "camera_matrix must be 3 x 3"),
    ({"image_width": 640, "image_height": 480, "camera_matrix": np.eye(3).tolist(),
      "distortion_coefficients": [0.1]}, "at least 4"),
    ({"image_width": 640, "image_height": 480, "camera_matrix": [[-1, 0, 0], [0, 1, 0], [0, 0, 1]],
      "distortion_coefficients": [0, 0, 0, 0]}, "fu must be a positive"),
])
def test_bad_calibration_files_name_the_file_and_key(tmp_path, content, message):
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(content))
    with pytest.raises(ValueError, match=message) as exc:
        load_calibration(path)
    assert "bad.json" in str(exc.value)
    with pytest.raises(ValueError, match="not found"):
        load_calibration(tmp_path / "none.yaml")
