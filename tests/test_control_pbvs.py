"""PBVS (vsrl.control.pbvs): the straight-line law on the kinematic camera of
test_control_closed_loop (exact projection, pose integrated with pinocchio.exp6), against IBVS
from the same start, and through the registry on the free camera and on the arm."""

import math

import numpy as np
import pinocchio as pin
import pytest

from servo_helpers import run_config
from test_control_closed_loop import K, POINTS, UV_DES, Z_DES, Camera
from vsrl.servo import registry as controllers
from vsrl.control import IBVS, Controller, IBVSConfig, ServoObservation
from vsrl.control.pbvs import PBVS, left_jacobian_inverse, theta_u

# A sizable start: 41 cm from the goal, 45 deg of rotation; all four points stay in view
# along both controllers' paths.
START = ([0.1, 0.05, -0.4], [-15.0, 10.0, 40.0])
UNBOUNDED = dict(dt=1.0, max_linear=1e9, max_angular=1e9)


def servo(ctl, cam, iterations, dt=1.0):
    """Run ``iterations`` steps; returns the camera centres (iterations + 1, 3) [m] in the
    world (= desired camera frame) and the outputs."""
    path, outs = [cam.oMc.translation.copy()], []
    for _ in range(iterations):
        out = ctl.compute(cam.observe())
        assert out.valid, out.reason
        cam.apply(out.twist, dt)
        path.append(cam.oMc.translation.copy())
        outs.append(out)
    return np.array(path), outs


def length(path):
    return float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())


def test_left_jacobian_inverse_matches_pinocchio_and_theta_u_inverts_exp():
    rng = np.random.default_rng(0)
    near_pi = (math.pi - 1e-9) * np.array([0.6, -0.8, 0.0])
    for phi in [*rng.normal(size=(5, 3)), np.array([1e-7, 0.0, -2e-7]), np.zeros(3), near_pi]:
        # exp6 translates by J_l(w) v and pinocchio's Jexp3(-w) is J_l(w).
        if np.linalg.norm(phi) < 3.0:  # J_l is singular at 2 pi, ill-conditioned near it
            np.testing.assert_allclose(left_jacobian_inverse(phi) @ pin.Jexp3(-phi), np.eye(3), atol=1e-12)
        np.testing.assert_allclose(theta_u(pin.exp3(phi)), phi, atol=1e-9)


def test_exact_pose_converges_along_a_straight_line_and_ibvs_does_not():
    lam = 0.1
    pbvs = PBVS(IBVSConfig(lam=lam, **UNBOUNDED), K, UV_DES, POINTS)
    assert isinstance(pbvs, Controller) and pbvs.learner is None
    path, outs = servo(pbvs, Camera(*START), 150)
    straight = float(np.linalg.norm(path[0]))  # the goal is the world origin
    ratio = length(path) / straight
    final = outs[-1].info.pbvs
    assert np.linalg.norm(path[-1]) < 1e-5 and final.rotation_error_deg < 1e-3
    assert ratio < 1.01
    # The gain's meaning: the estimated pose error shrinks by (1 - lam) per iteration, exactly
    # (the J_l^-1 correction makes the exponential map's step land on the line), down to
    # PnP's precision (its LM refinement stops at float epsilon, ~1e-7 relative): checked
    # while the error is above 1 mm.
    t = np.array([o.info.pbvs.translation_error for o in outs[:60]])
    theta = np.array([o.info.pbvs.rotation_error_deg for o in outs[:60]])
    np.testing.assert_allclose(t[1:] / t[:-1], 1 - lam, rtol=1e-5)
    np.testing.assert_allclose(theta[1:] / theta[:-1], 1 - lam, rtol=1e-5)
    assert outs[0].info.controller == "pbvs" and outs[0].info.step == 2
    assert outs[0].info.pbvs.n_points == 4 and outs[0].info.pbvs.reprojection_px < 1e-6

    ibvs_path, ibvs_outs = servo(IBVS(IBVSConfig(lam=lam, **UNBOUNDED), K, UV_DES, Z_DES), Camera(*START), 150)
    ibvs_ratio = length(ibvs_path) / straight
    print(f"path length / straight distance: PBVS {ratio:.5f}, IBVS {ibvs_ratio:.4f}")
    assert ibvs_outs[-1].info.ibvs.error_norm < 1e-3  # IBVS converges too, by a detour
    assert ibvs_ratio > 1.2


def test_reaches_the_goal_image_where_ippe_gives_nan():
    """At lam = 0.008 the servo passes within ~1e-6 m of the fronto-parallel goal, where
    OpenCV's IPPE returns NaN (iteration 1483 here); the SQPnP fallback keeps every iteration
    valid down to the goal."""
    ctl = PBVS(IBVSConfig(lam=0.008, **UNBOUNDED), K, UV_DES, POINTS)
    path, outs = servo(ctl, Camera(*START), 1600)
    assert np.linalg.norm(path[-1]) < 1e-5 and outs[-1].info.pbvs.error_norm < 0.01  # PnP precision floor
    assert length(path) / np.linalg.norm(path[-1] - path[0]) < 1.0 + 1e-5


def test_modelling_error_slows_the_translation_on_the_same_line():
    """depth.factor k = a k-times object model: the estimated translation is k times the true
    one, so it converges with gain k lam, still straight; calibration error leaves the end
    pose exact (both PnP estimates use the same wrong K and coincide at s = s*)."""
    lam, k = 0.1, 0.3
    pbvs = PBVS(IBVSConfig(lam=lam, **UNBOUNDED), K, UV_DES, POINTS, object_scale=k)
    path, outs = servo(pbvs, Camera(*START), 40)
    true_t = np.linalg.norm(path, axis=1)
    np.testing.assert_allclose(true_t[1:] / true_t[:-1], 1 - k * lam, rtol=1e-5)
    np.testing.assert_allclose(outs[0].info.pbvs.translation_error, k * true_t[0], rtol=1e-5)
    assert length(path) / (true_t[0] - true_t[-1]) < 1.0 + 1e-5

    # The wrong K makes the fronto-parallel target look tilted by ~20 deg (the 10 % aspect
    # error), so the estimate distorts the error and one mode decays at ~0.98 per iteration
    # instead of 1 - lam = 0.8; it still ends at the true goal.
    wrong = K.with_errors(1.05, 0.95, 1.10, 0.90)
    cam = Camera(*START)
    servo(PBVS(IBVSConfig(lam=0.2, **UNBOUNDED), wrong, UV_DES, POINTS), cam, 400)
    assert np.linalg.norm(cam.oMc.translation) < 1e-4
    assert np.degrees(np.linalg.norm(pin.log3(cam.oMc.rotation))) < 0.01


def test_saturation_respects_the_bounds_and_keeps_the_line():
    cfg = IBVSConfig(lam=0.5, dt=1.0, max_linear=0.01, max_angular=math.radians(2.0))
    path, outs = servo(PBVS(cfg, K, UV_DES, POINTS), Camera(*START), 60)
    assert outs[0].info.pbvs.saturation < 1.0
    for o in outs:
        assert np.linalg.norm(o.twist[:3]) <= 0.01 * (1 + 1e-9)
        assert np.linalg.norm(o.twist[3:]) <= math.radians(2.0) * (1 + 1e-9)
    # Every step lies on the segment from the start to the goal (to PnP's precision; an
    # exp6 of the scaled twist instead would leave it by O(lam theta) per step).
    direction = path[0] / np.linalg.norm(path[0])
    off_line = np.linalg.norm(path - np.outer(path @ direction, direction), axis=1)
    assert off_line.max() < 1e-5 * np.linalg.norm(path[0])


def test_translation_only_holds_the_rotation():
    cfg = IBVSConfig(lam=0.1, translation_only=True, **UNBOUNDED)
    path, outs = servo(PBVS(cfg, K, UV_DES, POINTS), Camera([0.03, -0.02, -0.1], [0, 0, 0]), 120)
    assert all(np.all(o.twist[3:] == 0.0) for o in outs)
    assert np.linalg.norm(path[-1]) < 1e-5 and length(path) / np.linalg.norm(path[0]) < 1.0 + 1e-6


def test_too_few_points_gives_a_zero_twist_and_a_reason():
    ctl = PBVS(IBVSConfig(), K, UV_DES, POINTS)
    obs = Camera([0.01, 0, 0], [0, 0, 5]).observe()
    vis = np.array([True, True, False, True])  # 3 points: P3P is ambiguous, PBVS stops
    out = ctl.compute(ServoObservation(np.where(vis[:, None], obs.uv, np.nan), vis, obs.depth))
    assert not out.valid and out.reason == "too few points for PnP (3 < 4)"
    np.testing.assert_array_equal(out.twist, np.zeros(6))
    assert out.info.controller == "none" and out.info.pbvs.n_points == 3
    none = ctl.compute(ServoObservation(np.full((4, 2), np.nan), np.zeros(4, bool), np.full(4, np.nan)))
    assert not none.valid and "0 < 4" in none.reason and math.isnan(none.info.pbvs.error_norm)
    with pytest.raises(ValueError, match="points_o"):
        PBVS(IBVSConfig(), K, UV_DES, POINTS[:3])


def test_registry_builds_pbvs():
    assert "pbvs" in controllers.names()
    assert controllers.get("pbvs").builder == "vsrl.servo.builders:pbvs"


def straight_ratio(arrays):
    """Path length over the straight distance from the start to where the servo stopped (the
    1 px stop is ~1 mm short of the goal, which the pose-error checks bound)."""
    p = arrays["camera_xyz_o"]
    return length(p) / float(np.linalg.norm(p[-1] - p[0]))


def test_free_camera_exact_features_from_table1_converges_straight():
    result, arrays, dp, dr = run_config(overrides=['controller.kind="pbvs"', 'scene.plant="free"',
                                                   'features.source="exact"'], max_iterations=1000)
    ratio = straight_ratio(arrays)
    print(f"free camera: {result.status} after {result.iterations} iterations, path / straight "
          f"{ratio:.5f}, pose error {dp * 1000:.2f} mm / {dr:.3f} deg")
    assert result.status == "converged"
    assert set(arrays["controller"]) == {"pbvs"}
    assert ratio < 1.01 and dp < 2e-3 and dr < 0.05


def test_arm_rendered_features_from_table1_converges():
    # lambda 0.02 rather than 0.008: the same straight path in ~330 iterations instead of ~810.
    result, arrays, dp, dr = run_config(overrides=['controller.kind="pbvs"', "ibvs.lam=0.02"],
                                        max_iterations=600)
    ratio = straight_ratio(arrays)
    print(f"arm, rendered: {result.status} after {result.iterations} iterations, path / straight "
          f"{ratio:.4f}, pose error {dp * 1000:.2f} mm / {dr:.3f} deg")
    assert result.status == "converged"
    assert np.all(arrays["visible"])
    assert ratio < 1.01 and dp < 2e-3 and dr < 0.1


def test_adaptive_gain_reads_the_pixel_error_as_in_ibvs():
    cfg = IBVSConfig(adaptive=(0.1, 0.01, 0.002), **UNBOUNDED)
    obs = Camera(*START).observe()
    info = PBVS(cfg, K, UV_DES, POINTS).compute(obs).info.pbvs
    assert info.error_norm == pytest.approx(np.linalg.norm(obs.uv - UV_DES))
    assert info.lam == pytest.approx(cfg.gain(info.error_norm))
    assert info.lam == pytest.approx(IBVS(cfg, K, UV_DES, Z_DES).compute(obs).info.ibvs.lam)


def test_visp_norm_evaluates_the_gain_on_the_pose_task_velocity():
    from vsrl.control.ibvs import AdaptiveGain

    cfg = IBVSConfig(adaptive=AdaptiveGain(0.1, 0.01, 0.002, norm="visp"), **UNBOUNDED)
    obs = Camera(*START).observe()
    ctl = PBVS(cfg, K, UV_DES, POINTS)
    out = ctl.compute(obs)
    R, t = ctl.pose_error(ctl.estimate_pose(obs.uv, obs.visible))
    x = float(np.max(np.abs(np.concatenate([R.T @ t, theta_u(R)]))))
    assert out.valid
    assert out.info.pbvs.lam == pytest.approx(cfg.adaptive(x))
    assert out.info.pbvs.lam != pytest.approx(cfg.adaptive(out.info.pbvs.error_norm))
