"""Learned controllers (issue 24.4): the residual's combination, its fallback, the gain
controller, policy files of each kind and a tiny training run of each recipe."""

import json
import math

import numpy as np
import pytest

from vsrl.control import IBVS, IBVSConfig, ServoObservation
from vsrl.control.residual import GainIBVS, ResidualIBVS, ResidualSettings, centring_twist, fade
from vsrl.vision.camera import Intrinsics

K = Intrinsics(fu=579.4, fv=579.4, u0=319.5, v0=239.5, width=640, height=480)
UV_D = np.array([[203.6, 123.6], [435.4, 123.6], [435.4, 355.4], [203.6, 355.4]])
Z_D = np.full(4, 0.5)


def _ibvs(**kw):
    cfg = IBVSConfig(adaptive=(0.04, 0.008, 0.0001), min_points=4, **kw)
    return IBVS(cfg, K, UV_D, Z_D)


def _obs(shift=(60.0, -40.0), visible=(True,) * 4, z=0.7):
    uv = UV_D * 0.8 + np.array([64.0, 48.0]) + np.asarray(shift)
    uv[~np.asarray(visible)] = np.nan
    return ServoObservation(uv, np.asarray(visible), np.full(4, z))


def test_zero_correction_is_ibvs_bit_for_bit():
    ibvs = _ibvs()
    for policy in (None, lambda x: np.zeros(6)):
        res = ResidualIBVS(_ibvs(), ResidualSettings(), policy, lambda o, b, w: np.zeros(20, np.float32))
        for shift in ((60.0, -40.0), (0.0, 0.0), (-150.0, 90.0)):
            obs = _obs(shift)
            assert np.array_equal(res.compute(obs).twist, ibvs.compute(obs).twist)


def test_combination_is_bounded_and_saturated(rng):
    s = ResidualSettings(max_linear=0.01, max_angular=math.radians(2.0))
    res = ResidualIBVS(_ibvs(), s)
    obs = _obs((120.0, -80.0))
    base, weight = res.step_inputs(obs)
    assert base.valid and weight == 1.0
    cfg = res.ibvs.config
    for _ in range(50):
        a = rng.uniform(-3.0, 3.0, 6)  # out of range: clipped to [-1, 1]
        t = res.combine(base, a, weight).twist
        d = t - base.twist
        # the correction alone is within its bounds unless the common saturation scaled the sum
        if np.linalg.norm(t[:3]) < cfg.max_linear - 1e-12 and np.linalg.norm(t[3:]) < cfg.max_angular - 1e-12:
            assert np.all(np.abs(d) <= s.bounds + 1e-15)
        assert np.linalg.norm(t[:3]) <= cfg.max_linear + 1e-12
        assert np.linalg.norm(t[3:]) <= cfg.max_angular + 1e-12


def test_fade_turns_the_residual_off_near_the_goal():
    s = ResidualSettings(fade_px=(20.0, 60.0))
    near = ServoObservation(UV_D + 1.0, np.ones(4, bool), Z_D)  # |e| = 2.8 px
    assert fade(near, UV_D, s.fade_px) == 0.0
    res = ResidualIBVS(_ibvs(), s, lambda x: np.ones(6), lambda o, b, w: np.zeros(20, np.float32))
    assert np.array_equal(res.compute(near).twist, _ibvs().compute(near).twist)
    assert fade(_obs(visible=(True, True, False, True)), UV_D, s.fade_px) == 1.0


def test_fallback_turns_toward_the_visible_points_and_holds_with_none():
    res = ResidualIBVS(_ibvs(), ResidualSettings(centre_gain=0.1))
    # two points visible on the left, above centre: IBVS (4 points needed) has no command
    uv = np.array([[80.0, 130.0], [75.0, 250.0], [np.nan, np.nan], [np.nan, np.nan]])
    obs = ServoObservation(uv, [True, True, False, False], [0.6, 0.6, np.nan, np.nan])
    assert not _ibvs().compute(obs).valid
    out = res.compute(obs)
    assert out.valid and out.info.controller == "centre"
    assert np.all(out.twist[:3] == 0.0) and out.twist[5] == 0.0
    assert out.twist[4] < 0.0  # centroid left of u0: x' = -(1 + x^2) wy > 0 moves it right
    assert out.twist[3] > 0.0  # centroid above v0 (y < 0): y' = (1 + y^2) wx > 0 moves it down
    # a correction rides on the fallback too
    moved = res.combine(out, np.ones(6), 1.0)
    assert moved.valid and not np.array_equal(moved.twist, out.twist)
    none = ServoObservation(np.full((4, 2), np.nan), np.zeros(4, bool), np.full(4, np.nan))
    assert centring_twist(none, K, 0.1, 1.0, 1.0) is None
    out = res.compute(none)
    assert not out.valid and np.all(out.twist == 0.0)
    assert np.all(res.combine(out, np.ones(6), 1.0).twist == 0.0)
    hold = ResidualIBVS(_ibvs(), ResidualSettings(fallback="hold"))
    assert not hold.compute(obs).valid


def test_gain_controller_spans_its_range_and_matches_constant_gain_ibvs():
    g = GainIBVS(_ibvs(), ResidualSettings(), (0.005, 0.1))
    assert g.gain(-1.0) == pytest.approx(0.005) and g.gain(1.0) == pytest.approx(0.1)
    assert g.gain(0.0) == pytest.approx(math.sqrt(0.005 * 0.1))
    obs = _obs((30.0, 20.0))
    const = IBVS(IBVSConfig(lam=0.05, min_points=4), K, UV_D, Z_D)
    a = 2.0 * math.log(0.05 / 0.005) / math.log(0.1 / 0.005) - 1.0
    assert np.allclose(g.with_gain(obs, g.gain(a)).twist, const.compute(obs).twist, rtol=1e-12, atol=0)
    assert g.ibvs.config.adaptive is not None  # the base's own settings are restored


def test_settings_reject_bad_values():
    for bad in (dict(max_linear=-1.0), dict(fade_px=(5.0, 5.0)), dict(fallback="spin"),
                dict(centre_gain=0.0)):
        with pytest.raises(ValueError):
            ResidualSettings(**bad)
    s = ResidualSettings(max_angular=math.radians(3.0))
    back = ResidualSettings.from_description(json.loads(json.dumps(s.describe())))
    assert back.describe() == s.describe() and back.max_angular == pytest.approx(s.max_angular, rel=1e-15)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A tiny training run of each recipe (256 steps, one environment, 40-step episodes) and its
    output folder."""
    import torch

    from vsrl.rl import training

    torch.set_num_threads(1)
    out = {}
    for name in ("residual", "gain", "end_to_end"):  # residual_learned_fallback: residual's code
        folder = tmp_path_factory.mktemp(name)
        assert training.main(["--recipe", name, "--steps", "256", "--envs", "1", "--episode-steps", "40", "--out", str(folder),
                             "--quiet"]) == 0
        out[name] = folder
    return out


@pytest.mark.parametrize("name", ["residual", "gain", "end_to_end"])
def test_each_recipe_trains_saves_and_runs_in_vsrl_run(trained, name, make_episode):
    from vsrl.control.residual import GainIBVS, ResidualIBVS
    from vsrl.rl.learned import EndToEndController
    from vsrl.rl.policy_file import load
    from vsrl.servo.episode import run_episode

    folder = trained[name]
    for f in ("policy.json", "policy.pt", "episodes.csv", "curves.png"):
        assert (folder / f).is_file()
    desc, _ = load(folder / "policy.json")
    assert desc["controller"]["kind"] == name and desc["training"]["steps"] >= 256
    assert desc["training"]["command"].startswith("vsrl train --recipe " + name)
    ep = make_episode('controller.kind="policy"', f'controller.policy="{folder / "policy.json"}"',
                      'features.source="exact"', 'scene.plant="free"', "controller.max_iterations=20",
                      task="6_1_1_ideal_qlearning")
    kind = {"residual": ResidualIBVS, "gain": GainIBVS, "end_to_end": EndToEndController}[name]
    assert isinstance(ep.controller, kind)
    result = run_episode(ep.env, ep.controller, seed=0)
    assert result.iterations > 1 and result.status in ("max_iterations", "converged")


def test_policy_file_round_trips_the_networks_actions(trained):
    from vsrl.rl.policy_file import load

    _, net = load(trained["residual"] / "policy.json")
    x = np.linspace(-1, 1, 20, dtype=np.float32)
    a = net.act(x)
    assert a.shape == (6,) and np.all(np.abs(a) <= 1.0)
    _, net2 = load(trained["residual"] / "policy.json")
    assert np.array_equal(net2.act(x), a)


def test_a_controller_section_without_its_settings_is_rejected(trained, tmp_path):
    from vsrl.rl.policy_file import PolicyError, load

    desc = json.loads((trained["gain"] / "policy.json").read_text())
    del desc["controller"]["lam_range"]
    (tmp_path / "policy.json").write_text(json.dumps(desc))
    (tmp_path / "policy.pt").write_bytes((trained["gain"] / "policy.pt").read_bytes())
    with pytest.raises(PolicyError, match="lam_range"):
        load(tmp_path / "policy.json")


def test_policy_fallback_lets_the_correction_alone_drive_within_its_own_bound():
    s = ResidualSettings(fallback="policy", max_angular=math.radians(2.0),
                         fallback_max_angular=math.radians(5.0))
    res = ResidualIBVS(_ibvs(), s, lambda x: np.array([0, 0, 0, 0, -1.0, 0]), lambda o, b, w: np.zeros(20))
    uv = np.array([[80.0, 130.0], [75.0, 250.0], [np.nan, np.nan], [np.nan, np.nan]])
    obs = ServoObservation(uv, [True, True, False, False], [0.6, 0.6, np.nan, np.nan])
    out = res.compute(obs)
    assert out.valid and out.twist[4] == pytest.approx(-math.radians(5.0)) and not out.twist[:4].any()
    # with every point in view IBVS drives again and the correction keeps its own bound
    full = _obs((120.0, -80.0))
    assert np.abs(res.compute(full).twist[4] - _ibvs().compute(full).twist[4]) <= math.radians(2.0) + 1e-12
    with pytest.raises(ValueError, match="fallback"):
        GainIBVS(_ibvs(), s, (0.005, 0.04))
