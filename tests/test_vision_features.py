"""Blob detection on synthetic anti-aliased images, and identity tracking."""

import cv2
import numpy as np
import pytest

from scipy.spatial.transform import Rotation

from vsrl.vision import ExactFeatures, Intrinsics, PointTracker, detect_blobs

SS = 16  # supersampling factor of the synthetic renderer
SHIFT = 4  # cv2 fixed-point bits for sub-pixel circle centres


def render_discs(width, height, centres, radii, bg=255, fg=0, rgb=False):
    """Anti-aliased discs: drawn at SS x resolution, box-filtered down (INTER_AREA).

    Low-res pixel i covers high-res pixels [SS i, SS i + SS), whose centre is at
    SS i + (SS - 1) / 2: that maps low-res centre coordinates to high-res ones.
    """
    hi = np.full((height * SS, width * SS), bg, np.uint8)
    for (u, v), r in zip(centres, radii):
        c = (int(round((SS * u + (SS - 1) / 2) * 2**SHIFT)), int(round((SS * v + (SS - 1) / 2) * 2**SHIFT)))
        cv2.circle(hi, c, int(round(r * SS * 2**SHIFT)), fg, -1, cv2.LINE_8, SHIFT)
    img = cv2.resize(hi, (width, height), interpolation=cv2.INTER_AREA)
    return cv2.cvtColor(img, cv2.COLOR_GRAY2RGB) if rgb else img


def grid_scene(rng, width=640, height=480, cols=6, rows=4, rmin=3.0, rmax=14.0):
    """Discs at random sub-pixel centres on a jittered grid (well separated)."""
    du, dv = width / cols, height / rows
    centres, radii = [], []
    for i in range(cols):
        for j in range(rows):
            centres.append([du * (i + 0.5) + rng.uniform(-8, 8), dv * (j + 0.5) + rng.uniform(-8, 8)])
            radii.append(rng.uniform(rmin, rmax))
    return np.array(centres), np.array(radii)


def match_errors(found, truth):
    d = np.linalg.norm(found[:, None, :] - truth[None, :, :], axis=2)
    return d.min(axis=0)


@pytest.mark.parametrize("grey_weighted,tol", [(True, 0.05), (False, 0.5)])
def test_centroids_subpixel_on_antialiased_discs(grey_weighted, tol):
    rng = np.random.default_rng(7)
    worst = 0.0
    for _ in range(10):
        centres, radii = grid_scene(rng)
        img = render_discs(640, 480, centres, radii, rgb=True)
        found, areas = detect_blobs(img, grey_weighted=grey_weighted)
        assert len(found) == len(centres)
        np.testing.assert_allclose(np.sort(areas), np.sort(np.pi * radii**2), rtol=0.25)
        worst = max(worst, match_errors(found, centres).max())
    print(f"max centroid error (grey_weighted={grey_weighted}): {worst:.4f} px")
    assert worst < tol


def test_bright_blobs_and_fixed_threshold():
    rng = np.random.default_rng(8)
    centres, radii = grid_scene(rng, cols=3, rows=2)
    img = render_discs(640, 480, centres, radii, bg=20, fg=230)
    found, _ = detect_blobs(img, dark=False, threshold=125)
    assert len(found) == len(centres) and match_errors(found, centres).max() < 0.05
    # Asked for dark blobs, a dark-background image shows none (only the background).
    assert len(detect_blobs(img, dark=True)[0]) == 0


def test_greyscale_177x144():
    centres = np.array([[40.3, 35.8], [130.6, 38.2], [45.1, 110.4], [128.9, 105.5]])
    img = render_discs(177, 144, centres, [5.0, 4.0, 6.0, 3.5])
    assert img.shape == (144, 177)
    found, _ = detect_blobs(img)
    assert len(found) == 4 and match_errors(found, centres).max() < 0.05


def test_rejects_border_touching_and_non_disc_shapes():
    centres = np.array([[100.2, 100.7], [300.0, 240.0], [3.0, 200.0], [636.5, 50.0], [320.0, 477.0]])
    img = render_discs(640, 480, centres, [8.0, 10.0, 8.0, 8.0, 8.0])
    cv2.line(img, (400, 100), (560, 300), 0, 3)                # thin stroke
    cv2.rectangle(img, (450, 350), (600, 470), 0, 2)           # outline (ring-like)
    cv2.rectangle(img, (50, 300), (250, 310), 0, -1)           # elongated bar
    found, _ = detect_blobs(img)
    assert len(found) == 2
    assert match_errors(found, centres[:2]).max() < 0.05
    # A dark frame around the whole image is one border component: rejected.
    framed = img.copy()
    cv2.rectangle(framed, (0, 0), (639, 479), 0, 5)
    assert len(detect_blobs(framed)[0]) == 2


def test_empty_and_uniform_images():
    assert detect_blobs(np.full((480, 640), 255, np.uint8))[0].shape == (0, 2)
    assert detect_blobs(np.zeros((480, 640, 3), np.uint8))[0].shape == (0, 2)
    noise = np.random.default_rng(0).integers(120, 130, (480, 640)).astype(np.uint8)
    assert len(detect_blobs(noise)[0]) == 0


def test_area_limits():
    img = render_discs(640, 480, [[100, 100], [300, 300]], [3.0, 20.0])
    assert len(detect_blobs(img, min_area=100)[0]) == 1
    assert len(detect_blobs(img, max_area=100)[0]) == 1


def test_bad_images():
    with pytest.raises(ValueError, match="uint8"):
        detect_blobs(np.zeros((10, 10), np.float32))
    with pytest.raises(ValueError, match="shape"):
        detect_blobs(np.zeros((10, 10, 2), np.uint8))


def test_four_blobs_640x480_rgb_repeatably():
    """The scene of the paper's target; its detection time is a figure of `python -m vsrl.bench micro`."""
    rng = np.random.default_rng(9)
    centres, radii = grid_scene(rng, cols=2, rows=2, rmin=8, rmax=15)
    img = render_discs(640, 480, centres, radii, rgb=True)
    found, areas = detect_blobs(img)
    assert len(found) == 4 and match_errors(found, centres).max() < 0.05
    again, areas_again = detect_blobs(img)  # no state between calls
    np.testing.assert_array_equal(again, found)
    np.testing.assert_array_equal(areas_again, areas)


# ---------------------------------------------------------------- tracker

MODEL = np.array([[-0.1, -0.1], [0.1, -0.1], [0.1, 0.1], [-0.1, 0.1], [0.0, 0.05]])  # [m]


def image_of(model, scale, angle, centre):
    """Similarity image of the model points (pixels), y down."""
    c, s = np.cos(angle), np.sin(angle)
    return (model @ np.array([[c, s], [-s, c]])) * scale + centre


def trajectory(n=400):
    """The pattern drifts left out of a 640x480 view (down to 1 point visible) and comes
    back, turns and zooms while in full view, then exits the bottom and returns. With a
    single point in view only a translation can be inferred, so rotation and zoom are
    slow then (0.05 rad, 3 % overall); the fits to >= 2 points absorb the rest."""
    t = np.linspace(0, 1, n)
    cx = 320 - 420 * np.sin(2 * np.pi * t) ** 2 * (t < 0.5)
    cy = 240 + 330 * np.sin(2 * np.pi * t) ** 2 * (t >= 0.5)
    middle = np.clip((t - 0.4) / 0.2, 0, 1)
    angle = 0.05 * np.sin(2 * np.pi * t) + 0.7 * np.sin(np.pi * middle)
    scale = 1000 * (1 + 0.03 * t + 0.3 * np.sin(np.pi * middle))
    return [image_of(MODEL, scale[k], angle[k], [cx[k], cy[k]]) for k in range(n)]


def inside(uv, w=640, h=480, margin=5):
    return (uv[:, 0] >= margin) & (uv[:, 0] <= w - 1 - margin) & (uv[:, 1] >= margin) & (uv[:, 1] <= h - 1 - margin)


def spurious_detections(rng, truth, n, min_dist):
    """Clutter blobs in the image, away from every true point (the tracker's assumption)."""
    out = []
    while len(out) < n:
        p = rng.uniform([0, 0], [640, 480])
        if np.linalg.norm(truth - p, axis=1).min() > min_dist:
            out.append(p)
    return np.array(out)


@pytest.mark.parametrize("mirror", [False, True])
def test_tracker_keeps_identities_through_exits_and_returns(mirror):
    rng = np.random.default_rng(3)
    frames = trajectory()
    if mirror:  # the model's in-plane frame is left-handed as seen in the image
        frames = [f * [1, -1] + [0, 479] for f in frames]
    tracker = PointTracker(MODEL, gate_px=20.0)
    tracker.reset(frames[0])
    counts = set()
    for truth in frames:
        vis = inside(truth)
        det = truth[vis] + rng.normal(0, 0.3, (vis.sum(), 2))
        clutter = spurious_detections(rng, truth, 2, min_dist=3 * 20.0)
        det = np.vstack([det, clutter])[rng.permutation(len(det) + len(clutter))]
        uv, visible = tracker.update(det)
        counts.add(int(vis.sum()))
        np.testing.assert_array_equal(visible, vis)
        np.testing.assert_allclose(uv[vis], truth[vis], atol=1.5)
        assert np.all(np.isnan(uv[~vis]))
    assert {1, 5} <= counts and len(counts) >= 4  # the sequence really lost and regained points


def test_tracker_follows_its_seed():
    """Sanity check that identities are not trivially right: seeding with the points in
    a rotated order makes the tracker follow the wrong identities."""
    frames = trajectory(50)
    tracker = PointTracker(MODEL)
    tracker.reset(frames[0][[1, 2, 3, 0, 4]])
    uv, _ = tracker.update(frames[1])
    assert not np.allclose(uv, frames[1], atol=1.5, equal_nan=True)


def test_tracker_reset_with_unknown_rows_and_loss_of_all():
    frames = trajectory(60)
    seed = frames[0].copy()
    seed[[1, 3]] = np.nan
    tracker = PointTracker(MODEL)
    tracker.reset(seed)
    uv, vis = tracker.update(frames[0])
    assert vis.all()  # the unknown rows were predicted from the homography of the others
    uv, vis = tracker.update(np.zeros((0, 2)))  # all lost for one frame
    assert not vis.any()
    uv, vis = tracker.update(frames[1])
    assert vis.all() and np.allclose(uv, frames[1])


def test_tracker_bad_inputs():
    with pytest.raises(ValueError):
        PointTracker(np.zeros((4, 3)))
    with pytest.raises(ValueError):
        PointTracker(MODEL, gate_px=0.0)
    with pytest.raises(ValueError):
        PointTracker(MODEL).reset(np.zeros((3, 2)))


# ---------------------------------------------------------------- pixel pipeline vs exact

PIPE_CAM = Intrinsics.from_fovy(45.0, 320, 240)  # small: the 16x supersampled render is costly
PIPE_POINTS_O = np.array([[-0.05, -0.05, 0.0], [0.05, -0.05, 0.0], [0.05, 0.05, 0.0], [-0.05, 0.05, 0.0]])
RADIUS_M = 0.008


def test_rendered_features_follow_exact_ones_along_a_camera_path():
    exact = ExactFeatures(PIPE_POINTS_O, PIPE_CAM, margin_px=8.0)
    tracker = PointTracker(PIPE_POINTS_O[:, :2], gate_px=10.0)
    n = 60
    worst, counts = 0.0, set()
    for k in range(n):
        t = k / (n - 1)
        oMc = np.eye(4)
        # Pan so that two points leave the view sideways and come back.
        oMc[:3, :3] = Rotation.from_euler("y", -36 * np.sin(np.pi * t), degrees=True).as_matrix()
        oMc[:3, 3] = [0.0, 0.0, -0.4 - 0.1 * t]
        uv, vis, Z = exact.measure(oMc)
        if k == 0:
            tracker.reset(uv)
        radii = PIPE_CAM.fu * RADIUS_M / Z[vis]
        img = render_discs(PIPE_CAM.width, PIPE_CAM.height, uv[vis], radii, rgb=True)
        uv_px, vis_px = tracker.update(detect_blobs(img)[0])
        np.testing.assert_array_equal(vis_px, vis)
        counts.add(int(vis.sum()))
        worst = max(worst, np.abs(uv_px[vis] - uv[vis]).max(initial=0.0))
    assert worst < 0.05
    assert min(counts) <= 2 and max(counts) == 4


SQUARE = np.array([[200.0, 120.0], [430.0, 120.0], [430.0, 350.0], [200.0, 350.0]])
SQUARE_MODEL = np.array([[0.0, 0.0], [0.1, 0.0], [0.1, 0.1], [0.0, 0.1]])
AREAS = np.array([250.0, 260.0, 240.0, 255.0])


def test_tracker_drops_a_blob_that_is_being_covered():
    """An occluder leaves a sliver of a point's disc 20 px from its centre (within the
    gate): with the blob areas the point counts as hidden, not as seen in the wrong place."""
    tracker = PointTracker(SQUARE_MODEL)
    tracker.reset(SQUARE)
    uv, vis = tracker.update(SQUARE, AREAS)
    assert vis.all()
    det = SQUARE.copy()
    det[3] += [-20.0, 5.0]
    areas = AREAS * [1.0, 1.0, 1.0, 0.02]
    uv, vis = tracker.update(det, areas)
    np.testing.assert_array_equal(vis, [True, True, True, False])
    # Without the areas the sliver is taken for the point (the check is what drops it).
    plain = PointTracker(SQUARE_MODEL)
    plain.reset(SQUARE)
    plain.update(SQUARE)
    assert plain.update(det)[1].all()
    # A returning point is checked against the others: a sliver is not it, a disc is.
    uv, vis = tracker.update(det, areas)
    assert not vis[3]
    uv, vis = tracker.update(SQUARE, AREAS * 0.97)
    assert vis.all() and np.allclose(uv, SQUARE)


def test_tracker_finds_a_target_that_moved_while_hidden():
    tracker = PointTracker(SQUARE_MODEL, gate_px=40.0)
    tracker.reset(SQUARE)
    tracker.update(SQUARE, AREAS)
    assert not tracker.update(np.zeros((0, 2)), np.zeros(0))[1].any()
    moved = SQUARE + [15.0, -80.0]  # farther than the gate from every prediction
    order = [2, 0, 3, 1]
    uv, vis = tracker.update(moved[order], AREAS[order])
    assert vis.all() and np.allclose(uv, moved)
    # Two stray blobs are not enough to claim the target back.
    tracker.update(np.zeros((0, 2)), np.zeros(0))
    assert not tracker.update(moved[:2] + 200.0, AREAS[:2])[1].any()
