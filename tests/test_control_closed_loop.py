"""IBVS (Eq 5) on a kinematic free-flying camera (the harness is reused by the hybrid test).

Test harness only: four 3-D points, exact projection with the Intrinsics, the camera
pose integrated with ``pinocchio.exp6`` of the commanded twist over one period.
"""

import math

import numpy as np
import pinocchio as pin
import pytest

from vsrl.control import IBVS, IBVSConfig, ServoObservation, saturate
from vsrl.vision.camera import Intrinsics


K = Intrinsics(600.0, 600.0, 319.5, 239.5, 640, 480)
POINTS = np.array([[-0.1, -0.1, 1.0], [0.1, -0.1, 1.0], [0.1, 0.1, 1.0], [-0.1, 0.1, 1.0]])  # world = desired camera


class Camera:
    def __init__(self, position, rpy_deg):
        self.oMc = pin.SE3(pin.rpy.rpyToMatrix(*np.radians(rpy_deg)), np.asarray(position, float))

    def observe(self, depth_factor=1.0):
        P = np.array([self.oMc.actInv(p) for p in POINTS])
        vis = K.in_front_and_inside(P)
        uv = K.project(P)
        uv[~vis] = np.nan
        return ServoObservation(uv, vis, np.where(vis, P[:, 2] * depth_factor, np.nan))

    def apply(self, twist, dt):
        self.oMc = self.oMc * pin.exp6(pin.Motion(np.asarray(twist) * dt))


UV_DES = K.project(POINTS)
Z_DES = POINTS[:, 2].copy()


def test_ibvs_error_decays_like_one_minus_lambda_per_iteration():
    lam = 0.008
    ctl = IBVS(IBVSConfig(lam=lam, dt=0.04), K, UV_DES, Z_DES)
    cam = Camera([0.01, -0.01, -0.02], [0.5, -0.5, 1.0])
    norms = []
    for _ in range(301):
        out = ctl.compute(cam.observe())
        assert out.valid
        norms.append(out.info.ibvs.error_norm)
        cam.apply(out.twist, 0.04)
    e = np.array(norms)
    k = np.arange(len(e))
    rel = np.abs(e - e[0] * (1 - lam) ** k) / (e[0] * (1 - lam) ** k)
    assert rel.max() < 0.02, rel.max()
    assert e[-1] / e[0] == pytest.approx((1 - lam) ** 300, rel=0.02)
    assert out.info.ibvs.rank == 6 and out.info.ibvs.lam == lam


def test_ibvs_desired_and_mean_modes_converge():
    for mode in ("desired", "mean"):
        ctl = IBVS(IBVSConfig(lam=0.1, interaction=mode), K, UV_DES, Z_DES)
        cam = Camera([0.02, 0.01, -0.05], [2.0, -1.0, 3.0])
        for _ in range(150):
            out = ctl.compute(cam.observe())
            cam.apply(out.twist, ctl.config.dt)
        assert out.info.ibvs.error_norm < 0.05, mode


def test_ibvs_too_few_points_gives_zero_twist():
    ctl = IBVS(IBVSConfig(), K, UV_DES, Z_DES)
    obs = Camera([0.01, 0, 0], [0, 0, 5]).observe()
    vis = np.array([True, True, False, False])
    out = ctl.compute(ServoObservation(np.where(vis[:, None], obs.uv, np.nan), vis, obs.depth))
    assert not out.valid and out.reason == "too few points"
    np.testing.assert_array_equal(out.twist, np.zeros(6))


def test_ibvs_unknown_depth_makes_a_point_unusable_in_current_mode():
    obs = Camera([0.01, 0, 0], [0, 0, 5]).observe()
    depth = obs.depth.copy()
    depth[:2] = np.nan
    obs = ServoObservation(obs.uv, obs.visible, depth)
    assert IBVS(IBVSConfig(), K, UV_DES, Z_DES).compute(obs).reason == "too few points"
    assert IBVS(IBVSConfig(interaction="desired"), K, UV_DES, Z_DES).compute(obs).valid


def test_ibvs_rank_deficient_gives_zero_twist():
    # three coincident points: rank 2 < 6
    uv = np.array([[300.0, 200.0]] * 3)
    ctl = IBVS(IBVSConfig(), K, uv + 10.0, np.ones(3))
    out = ctl.compute(ServoObservation(uv, [True] * 3, np.ones(3)))
    assert not out.valid and "rank" in out.reason and out.info.ibvs.rank < 6
    np.testing.assert_array_equal(out.twist, np.zeros(6))


def test_saturation_keeps_direction():
    cfg = IBVSConfig(lam=1.0, max_linear=0.01, max_angular=0.02)
    ctl = IBVS(cfg, K, UV_DES, Z_DES)
    obs = Camera([0.05, -0.05, -0.2], [5, -5, 10]).observe()
    raw = IBVS(IBVSConfig(lam=1.0, max_linear=1e9, max_angular=1e9), K, UV_DES, Z_DES).compute(obs).twist
    out = ctl.compute(obs)
    assert out.info.ibvs.saturation < 1.0
    assert np.linalg.norm(out.twist[:3]) <= 0.01 + 1e-12 and np.linalg.norm(out.twist[3:]) <= 0.02 + 1e-12
    cos = out.twist @ raw / (np.linalg.norm(out.twist) * np.linalg.norm(raw))
    assert cos == pytest.approx(1.0, abs=1e-12)
    tw, f = saturate(np.array([3.0, 4.0, 0, 0, 0, 0.1]), 1.0, 1.0)
    np.testing.assert_allclose(tw, [0.6, 0.8, 0, 0, 0, 0.02])
    assert f == pytest.approx(0.2)


def test_translation_only_gives_zero_rotation_and_converges_on_a_translation():
    ctl = IBVS(IBVSConfig(lam=0.1, translation_only=True), K, UV_DES, Z_DES)
    cam = Camera([0.03, -0.02, -0.1], [0, 0, 0])
    for _ in range(120):
        out = ctl.compute(cam.observe())
        np.testing.assert_array_equal(out.twist[3:], 0.0)
        cam.apply(out.twist, ctl.config.dt)
    assert out.info.ibvs.error_norm < 0.01 and out.info.ibvs.rank == 3


def test_adaptive_gain_and_config_validation():
    cfg = IBVSConfig(adaptive=(0.1, 0.01, 0.002))
    assert cfg.gain(0.0) == pytest.approx(0.1)
    assert cfg.gain(1e6) == pytest.approx(0.01)
    assert cfg.gain(10.0) == pytest.approx(0.09 * math.exp(-0.002 * 10 / 0.09) + 0.01)
    with pytest.raises(ValueError, match="lam"):
        IBVSConfig(lam=0.0)
    with pytest.raises(ValueError, match="interaction"):
        IBVSConfig(interaction="median")
    with pytest.raises(ValueError, match="lam_0"):
        IBVSConfig(adaptive=(0.01, 0.1, 1.0))


@pytest.mark.parametrize("mode", ["current", "desired", "mean"])
def test_ibvs_on_a_subset_uses_only_the_visible_points_rows(mode):
    """A point out of view drops its two rows of e and L, and nothing else: the twist equals
    that of an IBVS built on the three remaining points alone, and three points give rank 6."""
    obs = Camera([0.02, -0.01, -0.05], [2.0, -1.0, 3.0]).observe()
    vis = np.array([True, True, False, True])
    hidden = ServoObservation(np.where(vis[:, None], obs.uv, np.nan), vis, np.where(vis, obs.depth, np.nan))
    out = IBVS(IBVSConfig(lam=0.008, dt=1.0, interaction=mode), K, UV_DES, Z_DES).compute(hidden)
    three = IBVS(IBVSConfig(lam=0.008, dt=1.0, interaction=mode), K, UV_DES[vis], Z_DES[vis])
    ref = three.compute(ServoObservation(obs.uv[vis], np.ones(3, bool), obs.depth[vis]))
    assert out.valid and out.info.ibvs.n_points == 3 and out.info.ibvs.rank == 6
    np.testing.assert_allclose(out.twist, ref.twist, rtol=1e-12, atol=1e-15)
    assert out.info.ibvs.error_norm == pytest.approx(np.linalg.norm(obs.uv[vis] - UV_DES[vis]))
    full = IBVS(IBVSConfig(lam=0.008, dt=1.0, interaction=mode), K, UV_DES, Z_DES).compute(obs)
    assert not np.allclose(full.twist, out.twist)  # the hidden point did count when visible
