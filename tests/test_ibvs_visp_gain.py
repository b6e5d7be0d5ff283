"""ibvs.adaptive.norm (issue 24.6): "visp" evaluates ViSP's vpAdaptiveGain on ||L^+ e||_inf as
vpServo does, and reproduces the iteration counts ViSP documents for its IBVS tutorials on the
free camera (tutorial-boost-vs: 191 iterations at the constant gain 0.5, 91 with
vpAdaptiveGain(4, 0.4, 30)); "pixels", the default, does not (239)."""

import math

import numpy as np
import pytest

from vsrl.bench.peers import IBVS_TASK, build, free_overrides
from vsrl.control.ibvs import (IBVS, AdaptiveGain, IBVSConfig, adaptive_gain_law,
                               gain_argument)
from vsrl.control.observation import ServoObservation
from vsrl.servo.config import ConfigError, load_text
from vsrl.servo.episode import run_episode
from vsrl.sim.poses import make_pose, xyz_rpy_from_pose
from vsrl.vision.camera import Intrinsics
from vsrl.vision.interaction import estimate_interaction_matrix

# -- ViSP's tutorial (tutorial/visual-servo/ibvs/tutorial-ibvs-4pts-plotter*.cpp) ----------------
#: ViSP's sampling time (robot.setSamplingTime(0.040)): its gains are per second, ours per
#: iteration, so lam = lambda_visp * DT.
DT = 0.04
F_PX = 579.4  # the scene's fu = fv: pixels = F_PX * ViSP's normalised coordinates (+ u0, v0)


def _theta_u(tu) -> np.ndarray:
    """Rotation (3, 3) of a theta-u vector [rad] (ViSP's vpHomogeneousMatrix(t, tu))."""
    tu = np.asarray(tu, dtype=float)
    theta = np.linalg.norm(tu)
    k = tu / theta
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(theta) * K + (1.0 - math.cos(theta)) * K @ K


def visp_tutorial_overrides(lam: float, adaptive: str | None = None) -> list[str]:
    """The tutorial on vsrl's free camera. ViSP's object frame is put at the scene's target
    centre, axes as frame o's (the target is the same 0.2 m square, in the plane z = 0.5 of
    o, and rpy 0 looks along o's z), so the poses are oMc = oMobj inv(cMobj):
    cdMo = (0, 0, 0.75, tu 0) and cMo = (0.15, -0.1, 1, tu (10, -10, 50) deg).
    Exact features, true depths, current L, no noise, saturation out of reach (ViSP's
    simulator clips each component at 0.2 m/s and 0.7 rad/s, which this run never reaches), stop
    at sumSquare(e_xy) < 1e-4, i.e. |e| < 0.01 fu pixels (the episode's tolerance is set just
    under that, at 0.01 F_PX; :func:`visp_iterations` applies the exact one)."""
    oMobj = make_pose(np.eye(3), np.array([0.8, -0.6, 0.5]))
    cMobj = make_pose(_theta_u(np.radians([10.0, -10.0, 50.0])), np.array([0.15, -0.1, 1.0]))
    cdMobj = make_pose(np.eye(3), np.array([0.0, 0.0, 0.75]))
    start = xyz_rpy_from_pose(oMobj @ np.linalg.inv(cMobj))
    desired = xyz_rpy_from_pose(oMobj @ np.linalg.inv(cdMobj))
    out = free_overrides(lam, 1000) + [
        f"scene.control_dt={DT!r}", f"controller.tolerance_px={0.01 * F_PX!r}",
        f"start.position={[float(x) for x in start[0]]}", f"start.rpy_deg={[float(x) for x in start[1]]}",
        f"desired.position={[float(x) for x in desired[0]]}", f"desired.rpy_deg={[float(x) for x in desired[1]]}"]
    return out + ([f"ibvs.adaptive={adaptive}"] if adaptive else [])


def visp_iterations(overrides: list[str]) -> tuple[int, float, np.ndarray]:
    """ViSP's count ("Convergence in iter iterations": the index of the first measurement with
    sumSquare(e_xy) < 1e-4, i.e. the commands sent before it), the threshold in pixels
    (0.01 fu of the simulated camera, whose fu is MuJoCo's, 579.41) and the error norms [px]."""
    ep = build(IBVS_TASK, overrides)
    try:
        result = run_episode(ep.env, ep.controller, seed=0)
        traj = result.trajectory.arrays()
        fu, fv = ep.env.intrinsics.fu, ep.env.intrinsics.fv
    finally:
        ep.close()
    assert fu == fv and result.converged and traj["visible"].all()
    enorm = traj["error_norm"]  # row 0: the start, row k: after k commands
    threshold = 0.01 * fu
    return int(np.argmax(enorm < threshold)), threshold, enorm


#: vpAdaptiveGain(4, 0.4, 30) per iteration at 0.04 s: (4, 0.4, 30) * DT.
VISP_GAIN = "{lam_0 = 0.16, lam_inf = 0.016, slope = 1.2, norm = \"%s\"}"


def test_constant_gain_reproduces_visp_191_iterations():
    """The setup check: vpServo with lambda 0.5 (tutorial-ibvs-4pts-plotter.cpp)."""
    k, threshold, enorm = visp_iterations(visp_tutorial_overrides(0.5 * DT))
    assert k == 191
    assert enorm[k - 1] > threshold + 0.01 and enorm[k] < threshold - 0.01  # no tie at the threshold


def test_visp_norm_reproduces_visps_adaptive_tutorial_and_pixels_does_not():
    """tutorial-ibvs-4pts-plotter-gain-adaptive.cpp: ViSP documents 91 iterations."""
    k_visp, threshold, enorm = visp_iterations(visp_tutorial_overrides(0.5 * DT, VISP_GAIN % "visp"))
    assert k_visp == 91
    assert enorm[k_visp - 1] > threshold + 0.01 and enorm[k_visp] < threshold - 0.01
    # The same coefficients on the pixel error norm: |e| is hundreds of pixels, so the gain sits
    # at lam_inf far longer and the servo is slower than even the constant gain.
    k_pixels, _, _ = visp_iterations(visp_tutorial_overrides(0.5 * DT, VISP_GAIN % "pixels"))
    assert k_pixels != 91 and k_pixels > 191


# -- the law ---------------------------------------------------------------------------------
def test_gain_law_is_visps_and_works_on_arrays():
    lam_0, lam_inf, slope = 0.16, 0.016, 1.2
    assert adaptive_gain_law(0.0, lam_0, lam_inf, slope) == pytest.approx(lam_0, rel=1e-15)
    assert adaptive_gain_law(1e6, lam_0, lam_inf, slope) == pytest.approx(lam_inf, rel=1e-15)
    h = 1e-7  # the slope at 0 is -slope (ViSP's lambda'_0 with the sign dropped)
    d = (adaptive_gain_law(h, lam_0, lam_inf, slope) - lam_0) / h
    assert d == pytest.approx(-slope, rel=1e-5)
    # ViSP's coefficients: a exp(-b x) + c with a = lam_0 - lam_inf, b = slope / a, c = lam_inf.
    x = np.linspace(0.0, 2.0, 41)
    a, b, c = lam_0 - lam_inf, slope / (lam_0 - lam_inf), lam_inf
    batch = adaptive_gain_law(x, lam_0, lam_inf, slope)
    np.testing.assert_allclose(batch, a * np.exp(-b * x) + c, rtol=1e-14)
    np.testing.assert_allclose(batch, [adaptive_gain_law(float(v), lam_0, lam_inf, slope) for v in x],
                               rtol=1e-15)
    assert np.all(np.diff(batch) < 0)


def test_gain_argument_norms_batch_and_visp_is_unit_free():
    rng = np.random.default_rng(0)
    e, v = rng.normal(size=(5, 8)), rng.normal(size=(5, 6))
    np.testing.assert_allclose(gain_argument("pixels", e, v), np.linalg.norm(e, axis=1), rtol=1e-15)
    np.testing.assert_array_equal(gain_argument("visp", e, v), np.abs(v).max(axis=1))
    assert gain_argument("pixels", e[0], None) == pytest.approx(np.linalg.norm(e[0]), rel=1e-15)
    assert gain_argument("visp", None, v[0]) == np.abs(v[0]).max()
    with pytest.raises(ValueError, match="norm"):
        gain_argument("l1", e, v)
    # ||L^+ e||_inf is the same in pixels and in normalised coordinates (fu = fv).
    cam = Intrinsics(fu=F_PX, fv=F_PX, u0=319.5, v0=239.5, width=640, height=480)
    uv = np.array([[250.0, 180.0], [390.0, 200.0], [380.0, 300.0], [260.0, 290.0]])
    uv_d = np.array([[270.0, 190.0], [370.0, 190.0], [370.0, 290.0], [270.0, 290.0]])
    Z = np.array([0.9, 1.0, 1.1, 1.0])
    L_px = estimate_interaction_matrix("current", uv, Z, uv_d, Z, cam)
    v_px = np.linalg.pinv(L_px) @ (uv - uv_d).reshape(-1)
    xy = (uv - [319.5, 239.5]) / F_PX
    L_xy = L_px / F_PX  # each row of the pixel L is fu (or fv) times the normalised one
    v_xy = np.linalg.pinv(L_xy) @ ((uv - uv_d) / F_PX).reshape(-1)
    assert gain_argument("visp", None, v_px) == pytest.approx(gain_argument("visp", None, v_xy), rel=1e-12)
    assert xy.shape == (4, 2)


def test_ibvs_visp_gain_is_the_law_on_the_unit_gain_twist_and_pixels_is_unchanged():
    cam = Intrinsics(fu=F_PX, fv=F_PX, u0=319.5, v0=239.5, width=640, height=480)
    uv_d = np.array([[270.0, 190.0], [370.0, 190.0], [370.0, 290.0], [270.0, 290.0]])
    uv = uv_d + [[12.0, -7.0], [3.0, 5.0], [-4.0, 9.0], [6.0, 1.0]]
    obs = ServoObservation(uv, np.ones(4, bool), np.full(4, 0.5))
    L = estimate_interaction_matrix("current", uv, obs.depth, uv_d, obs.depth, cam)
    v1 = np.linalg.pinv(L) @ (uv - uv_d).reshape(-1)
    enorm = np.linalg.norm(uv - uv_d)
    for norm, x in (("visp", np.abs(v1).max()), ("pixels", enorm)):
        cfg = IBVSConfig(dt=1.0, max_linear=1e3, max_angular=1e3, adaptive=(0.16, 0.016, 1.2, norm))
        out = IBVS(cfg, cam, uv_d, np.full(4, 0.5)).compute(obs)
        lam = adaptive_gain_law(float(x), 0.16, 0.016, 1.2)
        assert out.info.ibvs.lam == pytest.approx(lam, rel=1e-12)
        np.testing.assert_allclose(out.twist, -lam * v1, rtol=1e-9, atol=1e-15)
    # The default is "pixels", and its twist is bit for bit the original expression.
    cfg = IBVSConfig(dt=1.0, adaptive=(0.16, 0.016, 1.2))
    assert cfg.adaptive.norm == "pixels"
    assert cfg.gain(enorm) == AdaptiveGain(0.16, 0.016, 1.2)(enorm)
    span = 0.16 - 0.016
    assert cfg.gain(enorm) == span * math.exp(-1.2 * enorm / span) + 0.016
    with pytest.raises(ValueError, match="visp"):  # a caller without L^+ e (PBVS) cannot use it
        IBVSConfig(adaptive=(0.16, 0.016, 1.2, "visp")).gain(enorm)


def test_norm_key_is_validated():
    text = IBVS_TASK.read_text()
    cfg = load_text(text, str(IBVS_TASK), ["ibvs.adaptive=" + VISP_GAIN % "visp"])
    assert cfg.ibvs.adaptive == AdaptiveGain(0.16, 0.016, 1.2, "visp")
    assert load_text(text, str(IBVS_TASK), ["ibvs.adaptive={lam_0 = 0.16, lam_inf = 0.016, slope = 1.2}"]
                     ).ibvs.adaptive.norm == "pixels"
    with pytest.raises(ConfigError, match=r"ibvs\.adaptive\.norm.*'inf'"):
        load_text(text, str(IBVS_TASK), ["ibvs.adaptive=" + VISP_GAIN % "inf"])
