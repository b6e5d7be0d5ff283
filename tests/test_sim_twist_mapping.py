"""Twist -> joint velocity mapping: DLS, singularity scaling and halt, speed limits, joint limits,
invalid commands (issue 2 point 5; properties of issue 7 point 3)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vsrl.sim.kinematics import ArmKinematics
from vsrl.sim.status import Status
from vsrl.sim.twist_mapping import TwistMappingConfig, map_twist, singularity_scale

CFG = TwistMappingConfig()
LOWER = np.full(6, -2 * np.pi)
UPPER = np.full(6, 2 * np.pi)


@pytest.fixture(scope="module")
def kin():
    return ArmKinematics()


def jacobian_with_condition(cond, seed=0):
    rng = np.random.default_rng(seed)
    U, _ = np.linalg.qr(rng.normal(size=(6, 6)))
    V, _ = np.linalg.qr(rng.normal(size=(6, 6)))
    return U @ np.diag(np.geomspace(1.0, 1.0 / cond, 6)) @ V.T


def test_dls_reproduces_the_twist_away_from_singularities(kin):
    q = np.array([-0.245, -1.23, 2.266, -2.607, -1.571, -1.816])
    J = kin.jacobian(q)
    twist = np.array([0.01, -0.02, 0.03, 0.05, -0.04, 0.02])
    cmd = map_twist(twist, J, q, kin.lower, kin.upper, CFG)
    assert cmd.status == Status.OK and cmd.scale == 1.0
    np.testing.assert_allclose(J @ cmd.qdot, twist, atol=1e-5)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_twist_is_rejected(bad):
    twist = np.zeros(6)
    twist[3] = bad
    cmd = map_twist(twist, np.eye(6), np.zeros(6), LOWER, UPPER, CFG)
    assert cmd.status == Status.INVALID_COMMAND
    assert np.all(cmd.qdot == 0)


def test_wrong_shape_is_rejected():
    cmd = map_twist(np.zeros(5), np.eye(6), np.zeros(6), LOWER, UPPER, CFG)
    assert cmd.status == Status.INVALID_COMMAND


def test_singularity_scaling_between_thresholds():
    assert singularity_scale(CFG.cond_soft * 0.5, CFG) == 1.0
    mid = 0.5 * (CFG.cond_soft + CFG.cond_hard)
    assert singularity_scale(mid, CFG) == pytest.approx(0.5)
    assert singularity_scale(CFG.cond_hard, CFG) == 0.0
    twist = np.full(6, 0.01)
    J = jacobian_with_condition(mid)
    full = J.T @ np.linalg.solve(J @ J.T + CFG.damping**2 * np.eye(6), twist)
    cmd = map_twist(twist, J, np.zeros(6), LOWER, UPPER, CFG)
    assert cmd.status == Status.OK
    assert cmd.condition == pytest.approx(mid, rel=1e-9)
    np.testing.assert_allclose(cmd.qdot, 0.5 * full, rtol=1e-9)


def test_singularity_halt_at_hard_threshold():
    cmd = map_twist(np.full(6, 0.01), jacobian_with_condition(CFG.cond_hard * 1.01),
                    np.zeros(6), LOWER, UPPER, CFG)
    assert cmd.status == Status.SINGULARITY_HALT
    assert np.all(cmd.qdot == 0)


def test_real_wrist_singularity_halts(kin):
    q = np.array([0.3, -1.2, 1.5, -1.9, 0.0, 0.4])  # wrist_2 = 0: wrist axes 1 and 3 align
    cmd = map_twist(np.full(6, 0.05), kin.jacobian(q), q, kin.lower, kin.upper, CFG)
    assert cmd.status == Status.SINGULARITY_HALT


def test_speed_limit_keeps_direction():
    J = np.eye(6) * 0.1
    twist = np.array([1.0, 0.5, 0.0, 0.0, 0.2, 0.0])  # needs 10 rad/s on joint 0
    cmd = map_twist(twist, J, np.zeros(6), LOWER, UPPER, CFG)
    assert cmd.status == Status.OK
    assert np.max(np.abs(cmd.qdot)) == pytest.approx(CFG.max_joint_speed)
    achieved = J @ cmd.qdot
    cos = achieved @ twist / (np.linalg.norm(achieved) * np.linalg.norm(twist))
    assert cos == pytest.approx(1.0, abs=1e-9)


def test_joint_limit_halts_only_toward_the_limit():
    q = np.zeros(6)
    q[2] = UPPER[2] - 0.5 * CFG.limit_margin_rad
    toward = np.zeros(6)
    toward[2] = 0.1
    cmd = map_twist(toward, np.eye(6), q, LOWER, UPPER, CFG)
    assert cmd.status == Status.JOINT_LIMIT_HALT and np.all(cmd.qdot == 0)
    cmd = map_twist(-toward, np.eye(6), q, LOWER, UPPER, CFG)
    assert cmd.status == Status.OK and cmd.qdot[2] < 0


def test_config_validation():
    with pytest.raises(ValueError, match="cond_soft"):
        TwistMappingConfig(cond_soft=200.0, cond_hard=100.0)
    with pytest.raises(ValueError, match="max_joint_speed"):
        TwistMappingConfig(max_joint_speed=float("nan"))
    with pytest.raises(ValueError, match="nullspace_speed_fraction"):
        TwistMappingConfig(nullspace_speed_fraction=1.5)
    with pytest.raises(ValueError, match="nullspace_gain"):
        TwistMappingConfig(nullspace_gain=-1.0)


def test_rest_posture_changes_nothing_for_six_joints(kin):
    """The null-space rule of redundant arms is skipped for the UR5: same qdot, bit for bit."""
    rng = np.random.default_rng(8)
    for q in rng.uniform(-np.pi, np.pi, size=(20, 6)):
        twist = rng.uniform(-0.05, 0.05, 6)
        J = kin.jacobian(q)
        a = map_twist(twist, J, q, kin.lower, kin.upper, CFG)
        b = map_twist(twist, J, q, kin.lower, kin.upper, CFG, q_rest=rng.uniform(-1, 1, 6))
        np.testing.assert_array_equal(a.qdot, b.qdot)
        assert (a.status, a.scale, a.condition) == (b.status, b.scale, b.condition)


finite = st.floats(-2.0, 2.0, allow_nan=False)


@settings(max_examples=150, deadline=None)
@given(q=st.lists(st.floats(-math.pi, math.pi), min_size=6, max_size=6),
       twist=st.lists(finite, min_size=6, max_size=6),
       gain=st.floats(1e-3, 1e3))
def test_properties_over_random_configurations(kin, q, twist, gain):
    q, twist = np.array(q), np.array(twist) * gain
    J = kin.jacobian(q)
    cmd = map_twist(twist, J, q, kin.lower, kin.upper, CFG)
    assert np.all(np.isfinite(cmd.qdot))
    assert np.max(np.abs(cmd.qdot), initial=0.0) <= CFG.max_joint_speed * (1 + 1e-12)
    if cmd.status == Status.OK and np.linalg.norm(twist) > 1e-9:
        # Direction kept: the achieved twist is a positive multiple of the command (DLS bias
        # is tiny below cond_soft).
        achieved = J @ cmd.qdot
        cos = achieved @ twist / (np.linalg.norm(achieved) * np.linalg.norm(twist))
        assert cos > 0.999
    if cmd.condition >= CFG.cond_hard:
        assert cmd.status == Status.SINGULARITY_HALT and np.all(cmd.qdot == 0)


@settings(max_examples=50, deadline=None)
@given(twist=st.lists(st.one_of(finite, st.just(float("nan")), st.just(float("inf"))),
                      min_size=6, max_size=6).filter(lambda t: not np.all(np.isfinite(t))))
def test_non_finite_never_reaches_the_actuators(twist):
    cmd = map_twist(np.array(twist), np.eye(6), np.zeros(6), LOWER, UPPER, CFG)
    assert cmd.status == Status.INVALID_COMMAND and np.all(cmd.qdot == 0)


# -- the safe envelope (envelope = "scale", issue 24 point 2) ------------------------------------

ENV = TwistMappingConfig(envelope="scale")
#: The UR5 at its wrist singularity (wrist_2 = 0: wrist axes 1 and 3 align) and just off it.
WRIST_SINGULAR = np.array([0.3, -1.2, 1.5, -1.9, 0.0, 0.4])


def wrist_near_singularity(kin, offset):
    q = WRIST_SINGULAR.copy()
    q[4] = offset
    return q


def test_default_mode_is_halt_and_envelope_is_validated():
    assert CFG.envelope == "halt"
    with pytest.raises(ValueError, match="envelope"):
        TwistMappingConfig(envelope="slow")
    with pytest.raises(ValueError, match="limit_horizon_s"):
        TwistMappingConfig(envelope="scale", limit_horizon_s=0.0)


def test_envelope_changes_nothing_away_from_singularities_and_limits(kin):
    """Far from both, the two modes give the same qdot, bit for bit."""
    rng = np.random.default_rng(3)
    lo, up = np.full(6, -10.0), np.full(6, 10.0)
    for q in rng.uniform(-np.pi, np.pi, size=(30, 6)):
        J = kin.jacobian(q)
        twist = rng.uniform(-0.05, 0.05, 6)
        a = map_twist(twist, J, q, lo, up, CFG)
        if a.status != Status.OK or a.condition > CFG.cond_soft:
            continue
        b = map_twist(twist, J, q, lo, up, ENV, jacobian_at=kin.jacobian)
        assert b.status == Status.OK and b.scale == a.scale
        np.testing.assert_array_equal(a.qdot, b.qdot)


def test_envelope_slows_only_motion_toward_the_singularity(kin):
    q = wrist_near_singularity(kin, 0.07)  # condition ~90: between cond_soft and cond_hard
    J = kin.jacobian(q)
    cond = np.linalg.cond(J)
    assert CFG.cond_soft < cond < CFG.cond_hard
    # Joint motions that only turn the wrist_2 joint toward / away from 0, as camera twists.
    toward, away = np.zeros(6), np.zeros(6)
    toward[4], away[4] = -0.05, 0.05
    for qdot, slowed in ((toward, True), (away, False)):
        cmd = map_twist(J @ qdot, J, q, kin.lower, kin.upper, ENV, jacobian_at=kin.jacobian)
        assert cmd.status == Status.OK and 0.0 <= cmd.scale <= 1.0
        if slowed:
            assert cmd.scale == pytest.approx(singularity_scale(cmd.condition, ENV))
            assert cmd.scale < 1.0
        else:
            assert cmd.scale == 1.0
            np.testing.assert_allclose(J @ cmd.qdot, J @ qdot, atol=1e-4)


def test_envelope_never_halts_at_the_hard_threshold_and_lets_the_arm_leave(kin):
    q = wrist_near_singularity(kin, 0.01)  # condition ~630
    J = kin.jacobian(q)
    assert np.linalg.cond(J) >= CFG.cond_hard
    toward, away = np.zeros(6), np.zeros(6)
    toward[4], away[4] = -0.05, 0.05
    stuck = map_twist(J @ toward, J, q, kin.lower, kin.upper, ENV, jacobian_at=kin.jacobian)
    assert stuck.status == Status.OK and stuck.scale == 0.0 and np.all(stuck.qdot == 0)
    leave = map_twist(J @ away, J, q, kin.lower, kin.upper, ENV, jacobian_at=kin.jacobian)
    assert leave.status == Status.OK and leave.scale == 1.0 and leave.qdot[4] > 0
    assert map_twist(J @ toward, J, q, kin.lower, kin.upper, CFG).status == Status.SINGULARITY_HALT


def test_envelope_scales_toward_a_joint_limit_and_frees_motion_away():
    J = np.eye(6)
    toward = np.zeros(6)
    toward[2] = 0.1
    # Far from the limit: nothing changes.
    far = map_twist(toward, J, np.zeros(6), LOWER, UPPER, ENV)
    assert far.scale == pytest.approx(1.0, abs=1e-5)
    previous = 1.0
    for room in (0.04, 0.02, 0.01, 0.0, -0.01):  # [rad] to the margin's edge
        q = np.zeros(6)
        q[2] = UPPER[2] - CFG.limit_margin_rad - room
        cmd = map_twist(toward, J, q, LOWER, UPPER, ENV)
        assert cmd.status == Status.OK and 0.0 <= cmd.scale <= previous
        # One factor: the direction of the DLS solution is kept.
        assert np.count_nonzero(cmd.qdot) <= 1 and cmd.qdot[2] >= 0
        # Held for the horizon, the joint does not pass the margin's edge.
        assert cmd.qdot[2] * ENV.limit_horizon_s <= max(room, 0.0) + 1e-12
        previous = cmd.scale
        away = map_twist(-toward, J, q, LOWER, UPPER, ENV)
        assert away.status == Status.OK and away.scale == pytest.approx(1.0, abs=1e-5)
        assert away.qdot[2] < 0
    assert previous == 0.0  # at and inside the margin, motion toward the limit is zero


@settings(max_examples=150, deadline=None)
@given(q=st.lists(st.floats(-math.pi, math.pi), min_size=6, max_size=6),
       twist=st.lists(finite, min_size=6, max_size=6),
       gain=st.floats(1e-3, 1e3))
def test_envelope_properties_over_random_configurations(kin, q, twist, gain):
    """Never a halt; scale in [0, 1]; speed limit kept; no joint pushed further into its margin."""
    q, twist = np.array(q), np.array(twist) * gain
    J = kin.jacobian(q)
    cmd = map_twist(twist, J, q, kin.lower, kin.upper, ENV, jacobian_at=kin.jacobian)
    assert cmd.status == Status.OK
    assert 0.0 <= cmd.scale <= 1.0
    assert np.all(np.isfinite(cmd.qdot))
    assert np.max(np.abs(cmd.qdot), initial=0.0) <= ENV.max_joint_speed * (1 + 1e-12)
    margin = ENV.limit_margin_rad
    inside_up = q >= kin.upper - margin
    inside_lo = q <= kin.lower + margin
    assert not np.any(cmd.qdot[inside_up] > 0) and not np.any(cmd.qdot[inside_lo] < 0)


def test_random_twists_on_the_ur5_never_halt_in_the_envelope(kin):
    """A random walk of twists through the UR5's joint space (Euler steps of the mapped qdot):
    the halting mapping stops it, the envelope keeps every step OK and inside the limits."""
    rng = np.random.default_rng(0)
    dt = 0.2  # the re-map interval on the paper's clock (1 s / 20 sub-steps x 4)
    halts = 0
    for walk in range(4):
        q = np.array([-0.06, -1.834, 1.415, -1.066, -1.481, -1.544])  # the Table 1 start's IK
        for _ in range(60):
            # IBVS's bounds, as the "twist" action scales [-1, 1]^6.
            twist = rng.uniform(-1, 1, 6) * np.array([0.25] * 3 + [math.radians(30)] * 3)
            J = kin.jacobian(q)
            halts += map_twist(twist, J, q, kin.lower, kin.upper, CFG).status != Status.OK
            cmd = map_twist(twist, J, q, kin.lower, kin.upper, ENV, jacobian_at=kin.jacobian)
            assert cmd.status == Status.OK
            q = q + dt * cmd.qdot
            assert np.all(q >= kin.lower) and np.all(q <= kin.upper)
    assert halts > 0  # the walk does meet what the halting mapping stops at
