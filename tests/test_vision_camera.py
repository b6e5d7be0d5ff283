"""Camera model: projection, round trips, MuJoCo fovy convention, validation."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vsrl.vision import Intrinsics

CAM = Intrinsics.from_fovy(45.0, 640, 480)


def random_points_in_view(rng, n, cam=CAM, zmin=0.2, zmax=5.0):
    uv = rng.uniform([0, 0], [cam.width - 1, cam.height - 1], size=(n, 2))
    Z = rng.uniform(zmin, zmax, n)
    return np.column_stack([cam.to_normalized(uv) * Z[:, None], Z]), uv


@settings(max_examples=50, deadline=None)
@given(
    fovy=st.floats(10, 150),
    w=st.integers(16, 2000),
    h=st.integers(16, 2000),
    seed=st.integers(0, 2**32 - 1),
)
def test_projection_round_trip(fovy, w, h, seed):
    cam = Intrinsics.from_fovy(fovy, w, h).with_errors(1.05, 0.95, 1.1, 0.9)
    rng = np.random.default_rng(seed)
    P, uv = random_points_in_view(rng, 20, cam)
    np.testing.assert_allclose(cam.project(P), uv, atol=1e-8)
    np.testing.assert_allclose(cam.to_pixels(cam.to_normalized(uv)), uv, atol=1e-9)
    # Eq 6 in matrix form: K [X/Z, Y/Z, 1]^T.
    hom = (cam.K @ (P / P[:, 2:]).T).T
    np.testing.assert_allclose(hom[:, :2], uv, atol=1e-8)


@pytest.mark.parametrize("fovy,w,h", [(45.0, 640, 480), (60.0, 177, 144), (90.0, 101, 33)])
def test_from_fovy_conventions(fovy, w, h):
    cam = Intrinsics.from_fovy(fovy, w, h)
    assert cam.fu == cam.fv
    np.testing.assert_allclose(cam.project([[0.0, 0.0, 2.0]])[0], [cam.u0, cam.v0])
    assert (cam.u0, cam.v0) == ((w - 1) / 2, (h - 1) / 2)
    t = math.tan(math.radians(fovy) / 2)
    # Rays along the top and bottom edges of the field of view hit the image edges.
    np.testing.assert_allclose(cam.project([[0.0, -t, 1.0]])[0, 1], -0.5, atol=1e-9)
    np.testing.assert_allclose(cam.project([[0.0, t, 1.0]])[0, 1], h - 0.5, atol=1e-9)
    # Square pixels: the horizontal edge is at the aspect-scaled tangent.
    np.testing.assert_allclose(cam.project([[t * w / h, 0.0, 1.0]])[0, 0], w - 0.5, atol=1e-9)


def test_visibility():
    P = np.array([
        [0.0, 0.0, 1.0],     # centre
        [0.0, 0.0, -1.0],    # behind
        [0.0, 0.0, 0.0],     # on the camera plane
        [10.0, 0.0, 1.0],    # far right
    ])
    np.testing.assert_array_equal(CAM.in_front_and_inside(P), [True, False, False, False])
    assert np.all(np.isnan(CAM.project(P)[1:3]))
    # The pixel-centre range is inclusive, and the margin shrinks it.
    corner = np.column_stack([CAM.to_normalized([[0.0, 0.0], [639.0, 479.0]]), [1.0, 1.0]])
    assert CAM.in_front_and_inside(corner).all()
    assert not CAM.in_front_and_inside(corner, margin_px=1.0).any()
    inner = np.column_stack([CAM.to_normalized([[3.0, 3.0]]), [1.0]])
    assert CAM.in_front_and_inside(inner, margin_px=3.0).all()


def test_with_errors_paper_calibration():
    bad = CAM.with_errors(1.05, 0.95, 1.10, 0.90)
    assert bad.fu == pytest.approx(1.05 * CAM.fu) and bad.fv == pytest.approx(0.95 * CAM.fv)
    assert bad.u0 == pytest.approx(1.10 * CAM.u0) and bad.v0 == pytest.approx(0.90 * CAM.v0)
    assert (bad.width, bad.height) == (CAM.width, CAM.height)
    assert CAM.with_errors() == CAM


def test_scaled_to_keeps_rays():
    small = CAM.scaled_to(320, 240)
    assert small.fu == pytest.approx(CAM.fu / 2)
    # The same ray hits the same place relative to the image edges.
    rng = np.random.default_rng(1)
    P, uv = random_points_in_view(rng, 10)
    edge_rel_big = (CAM.project(P) + 0.5) / [CAM.width, CAM.height]
    edge_rel_small = (small.project(P) + 0.5) / [small.width, small.height]
    np.testing.assert_allclose(edge_rel_big, edge_rel_small, atol=1e-12)
    back = small.scaled_to(640, 480)
    np.testing.assert_allclose([back.fu, back.fv, back.u0, back.v0],
                               [CAM.fu, CAM.fv, CAM.u0, CAM.v0], rtol=1e-12)


@pytest.mark.parametrize("kwargs,field", [
    (dict(fu=0.0), "fu"), (dict(fv=-1.0), "fv"), (dict(fu=math.inf), "fu"),
    (dict(fv=math.nan), "fv"), (dict(u0=math.nan), "u0"), (dict(v0=math.inf), "v0"),
    (dict(width=0), "width"), (dict(height=-3), "height"), (dict(width=640.0), "width"),
])
def test_invalid_intrinsics(kwargs, field):
    args = dict(fu=500.0, fv=500.0, u0=319.5, v0=239.5, width=640, height=480) | kwargs
    with pytest.raises(ValueError, match=field):
        Intrinsics(**args)


def test_invalid_arguments():
    with pytest.raises(ValueError, match="fovy"):
        Intrinsics.from_fovy(0.0, 640, 480)
    with pytest.raises(ValueError, match="height"):
        Intrinsics.from_fovy(45.0, 640, 0)
    with pytest.raises(ValueError, match="width"):
        CAM.scaled_to(0, 10)
    with pytest.raises(ValueError, match="P_c"):
        CAM.project(np.zeros((3, 2)))
