"""The AprilTag target (issue 26 item 1, docs/tag.md): the printed sheet, the corners the
detector finds in the render against the exact projection (Table 1 and Table 2 starts, the
lighting range, a strong lens), IPPE_SQUARE, and IBVS / PBVS converging on the tag."""

import numpy as np
import pytest
from servo_helpers import assert_bad_setting, build, run

from vsrl.sim import poses
from vsrl.sim.lighting import LightingRandomization, LightingState
from vsrl.vision import tag
from vsrl.vision.camera import Intrinsics
from vsrl.vision.depth import pose_from_points, square_frame
from vsrl.vision.exact import invert_pose, points_in_camera

FREE_TAG = ['scene.plant="free"', 'scene.target="apriltag"', 'controller.kind="ibvs"',
            'disturbances.noise_sigma_px=0.0', "disturbances.calibration=[1.0, 1.0, 1.0, 1.0]",
            "depth.factor=1.0", 'run.rerun="off"', "run.figures=false"]
DESIRED = ((0.8, -0.6, 0.0), (0.0, 0.0, 0.0))
TABLE1 = ((0.688, -0.7, -0.5), (5.0, -5.0, 5.0))
TABLE2 = ((0.6, -0.41, -0.5), (5.0, 40.0, -5.0))
STRONG_LENS = "camera.distortion=[-0.25, 0.08, 0.0, 0.0, 0.0]"
LIGHT = LightingRandomization()


@pytest.fixture(scope="module")
def episode():
    ep = build(*FREE_TAG, task="6_3_ibvs")
    yield ep
    ep.close()


def measure_at(env, pose, state: LightingState | None = None):
    """(measured uv (4, 2) as the controller gets them, visible (4,), the raw corners in the
    camera's image, the exact projection in the ideal image, the projection in the camera's
    image) with the camera at ``pose`` (position, rpy)."""
    env.lighting.apply(state or LightingState())
    env.task.set_start_pose(*pose)
    ts = env.dm_env.reset()
    oMc = ts.observation["camera_pose"]
    image = env._through_lens(ts.observation["image"])
    env.features.seed(oMc)
    uv, visible, _, raw = env.features.measure(image, oMc, noisy=False)
    ideal = env.intrinsics.project(points_in_camera(oMc, env.features.points_o))
    seen = ideal if env.lens is None else env.lens.distort_pixels(ideal, env.intrinsics)
    return uv, visible, raw, ideal, seen


def test_the_sheet_is_the_marker_inside_a_white_quiet_zone():
    sheet = tag.sheet_image("tag36h11", 0)
    side = sheet.shape[0]
    m = side // 10  # tag36h11: 8 cells across the black square, one more of quiet zone per side
    assert sheet.shape == (320, 320)
    assert tag.SHEET_SIZE_M / tag.TAG_SIZE_M == pytest.approx(side / (side - 2 * m))
    white = np.ones_like(sheet, bool)
    white[m:-m, m:-m] = False
    assert (sheet[white] > 200).all()
    assert (sheet[m:m + 32, m:-m] < 50).all()  # the black border cell
    found = tag.TagDetector().detect(np.pad(sheet, 40, constant_values=245))
    assert found is not None and found.tag_id == 0
    # The corners in the tag's order: top-left, top-right, bottom-right, bottom-left; the
    # square's edges lie half a pixel outside its outermost black pixels.
    lo, hi = 40 + m - 0.5, 40 + side - m - 0.5
    np.testing.assert_allclose(found.corners, [[lo, lo], [hi, lo], [hi, hi], [lo, hi]], atol=0.1)


@pytest.mark.parametrize("family", sorted(tag.FAMILIES))
def test_every_family_prints_a_tag_its_detector_reads(family):
    n = tag.family_size(family)
    sheet = np.pad(tag.sheet_image(family, n - 1), 40, constant_values=245)
    assert tag.TagDetector(family, n - 1).detect(sheet) is not None
    assert tag.TagDetector(family, 0).detect(sheet) is None  # another id of the family: ignored


def test_ippe_square_gives_the_pose_of_the_exact_corners():
    K = Intrinsics(579.4, 579.4, 319.5, 239.5, 640, 480)
    P = np.array([[0.7, -0.7, 0.5], [0.9, -0.7, 0.5], [0.9, -0.5, 0.5], [0.7, -0.5, 0.5]])
    assert square_frame(P) is not None and square_frame(P[[0, 2, 1, 3]]) is None
    oMc = poses.pose_from_xyz_rpy(*TABLE1)
    uv = K.project(points_in_camera(oMc, P))
    cMo = pose_from_points(uv, np.ones(4, bool), K, P, method=tag.PNP_METHOD)
    np.testing.assert_allclose(cMo, invert_pose(oMc), atol=1e-9)
    assert pose_from_points(uv, np.array([1, 1, 1, 0], bool), K, P, method=tag.PNP_METHOD) is None


@pytest.mark.parametrize("pose,visible", [(DESIRED, [1, 1, 1, 1]), (TABLE1, [1, 1, 1, 1]),
                                          (TABLE2, [0, 1, 1, 0])])
def test_corners_lie_within_0_3_px_of_the_projection_in_point_order(episode, pose, visible):
    """The whole tag (desired pose, Table 1): its corners by the tag's order; Table 2's start
    cuts the tag, and the two corners in view come through the tracker (docs/tag.md)."""
    uv, vis, _, ideal, _ = measure_at(episode.env, pose)
    assert vis.tolist() == [bool(v) for v in visible]
    err = np.linalg.norm(uv[vis] - ideal[vis], axis=1)
    assert err.max() < 0.3, err
    if pose is TABLE1:
        assert err.max() < 0.1, err  # the edge-line refinement: 0.02-0.05 px measured


@pytest.mark.parametrize("pose,visible", [(TABLE1, [1, 1, 1, 1]), (TABLE2, [0, 1, 1, 0])])
def test_the_tag_is_found_over_the_lighting_range(episode, pose, visible):
    """The whole tag, and the cut tag's corners in view (Otsu's level, not the fixed 60 that
    loses them in dim light)."""
    corners = [LightingState(i, t, p) for i in LIGHT.intensity for p in LIGHT.plate
               for t in ((LIGHT.tilt_deg, -LIGHT.tilt_deg), (-LIGHT.tilt_deg, LIGHT.tilt_deg))]
    dim_step = LightingState(LIGHT.intensity[0] * LIGHT.step_factor, (0.0, 0.0), LIGHT.plate[0])
    for state in corners + [dim_step]:
        uv, vis, _, ideal, _ = measure_at(episode.env, pose, state)
        assert vis.tolist() == [bool(v) for v in visible], state
        assert np.linalg.norm(uv[vis] - ideal[vis], axis=1).max() < 0.3, state
    episode.env.lighting.apply(LightingState())


def test_a_strong_lens_keeps_the_corners_within_0_3_px(make_episode):
    env = make_episode(*FREE_TAG, STRONG_LENS, task="6_3_ibvs").env
    for pose in (DESIRED, TABLE1):
        uv, vis, raw, ideal, seen = measure_at(env, pose)
        assert vis.all()
        assert np.linalg.norm(raw - seen, axis=1).max() < 0.3  # in the distorted image
        assert np.linalg.norm(uv - ideal, axis=1).max() < 0.3  # undistorted, as the controller sees


@pytest.mark.parametrize("kind", ["ibvs", "pbvs"])
def test_ibvs_and_pbvs_converge_on_the_tag_from_table1(kind, make_episode):
    ep = make_episode(*FREE_TAG, f'controller.kind="{kind}"', "ibvs.lam=0.25",
                      "controller.tolerance_px=1.0", task="6_3_ibvs")
    result = run(ep, max_iterations=40)
    assert result.status == "converged", result.status
    arrays = result.trajectory.arrays()
    assert np.all(arrays["visible"])
    final = poses.pose_from_xyz_rpy(arrays["camera_xyz_o"][-1], arrays["camera_rpy_deg_o"][-1])
    dp, _ = poses.pose_error(final, poses.pose_from_xyz_rpy(*DESIRED))
    assert dp < 0.005


@pytest.mark.parametrize("override,key", [("scene.tag_id=587", "scene.tag_id"),
                                          ('scene.tag_family="tag99h9"', "scene.tag_family"),
                                          ("scene.tag_id=-1", "scene.tag_id")])
def test_a_bad_tag_exits_2_naming_the_key(override, key, capsys):
    assert_bad_setting(capsys, key, 'scene.target="apriltag"', override)
