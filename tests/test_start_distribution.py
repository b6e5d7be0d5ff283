"""Start distributions (issue 24.1, docs/starts.md): the box and the shell, the redraw rule, the
[start] keys, and ServoEnv.reset drawing from its own seed stream."""

import math
from pathlib import Path

import numpy as np
import pytest

from vsrl.servo.config import ConfigError, load_text
from vsrl.servo.env import ServoEnv
from vsrl.sim import poses
from vsrl.sim.plants import PlantError
from vsrl.sim.start_distribution import (StartBox, StartError, StartShell, draw_valid,
                                         points_in_view, sees_every_point)
from vsrl.vision.camera import Intrinsics

TASKS = Path(__file__).resolve().parents[1] / "tasks"
K = Intrinsics(579.4, 579.4, 319.5, 239.5, 640, 480)
CENTER = np.array([0.8, -0.6, 0.5])
POINTS = CENTER + np.array([[-0.1, -0.1, 0.0], [0.1, -0.1, 0.0], [0.1, 0.1, 0.0], [-0.1, 0.1, 0.0]])
TABLE1 = poses.pose_from_xyz_rpy((0.688, -0.7, -0.5), (5.0, -5.0, 5.0))
DESIRED = poses.pose_from_xyz_rpy((0.8, -0.6, 0.0), (0.0, 0.0, 0.0))
FREE = ['scene.plant="free"', 'features.source="exact"', 'run.rerun="off"']


def env_of(text: str = "", overrides=(), task: str | None = None) -> ServoEnv:
    source = "<test>"
    if task is not None:
        source = str(TASKS / f"{task}.toml")
        text = Path(source).read_text()
    return ServoEnv(load_text(text, source, ['run.rerun="off"', *overrides]), source)


def draw(dist, rng, **kw):
    return dist.draw(rng, start_oMc=TABLE1, desired_oMc=DESIRED, target_center_o=CENTER, **kw)


# -- the shapes -------------------------------------------------------------------------------
def test_box_draws_lie_inside_the_box_around_the_start():
    box = StartBox(position_m=(0.05, 0.02, 0.1), rpy_deg=(5.0, 1.0, 10.0))
    xyz0, rpy0 = poses.xyz_rpy_from_pose(TABLE1)
    rng = np.random.default_rng(0)
    d = np.array([np.concatenate([a - xyz0, b - rpy0])
                  for a, b in (poses.xyz_rpy_from_pose(draw(box, rng)) for _ in range(500))])
    half = np.array([0.05, 0.02, 0.1, 5.0, 1.0, 10.0])
    assert np.all(np.abs(d) <= half + 1e-9)
    assert np.all(np.abs(d).max(axis=0) > 0.9 * half)  # the box is filled, not a corner of it


def test_a_zero_box_is_the_start_itself():
    oMc = draw(StartBox((0.0, 0.0, 0.0), (0.0, 0.0, 0.0)), np.random.default_rng(1))
    assert np.allclose(oMc, TABLE1, atol=1e-12)


@pytest.mark.parametrize("tilt", [0.0, 5.0])
def test_shell_draws_have_their_distance_elevation_and_look_at_the_centre(tilt):
    shell = StartShell(distance_m=(0.4, 0.8), elevation_deg=(10.0, 30.0), azimuth_deg=(-180.0, 180.0),
                       roll_deg=(-45.0, 45.0), tilt_deg=tilt)
    rng = np.random.default_rng(2)
    back = -DESIRED[:3, 2]  # from the target towards the desired camera
    for _ in range(300):
        oMc = draw(shell, rng)
        assert np.allclose(oMc[:3, :3].T @ oMc[:3, :3], np.eye(3), atol=1e-12)
        assert np.linalg.det(oMc[:3, :3]) == pytest.approx(1.0)
        offset = oMc[:3, 3] - CENTER
        d = np.linalg.norm(offset)
        assert 0.4 - 1e-12 <= d <= 0.8 + 1e-12
        elevation = math.degrees(math.acos(np.clip(offset @ back / d, -1, 1)))
        assert 10.0 - 1e-9 <= elevation <= 30.0 + 1e-9
        # the optical axis points at the centre, up to the two tilts (each <= tilt)
        look = -offset / d  # atan2: acos loses digits near 0
        off_axis = math.degrees(math.atan2(np.linalg.norm(np.cross(oMc[:3, 2], look)), oMc[:3, 2] @ look))
        assert off_axis <= math.sqrt(2) * tilt + 1e-9


def test_shell_roll_turns_about_the_optical_axis():
    """Roll 0 keeps the desired camera's x axis (projected); a roll range turns it by up to it."""
    shell = StartShell(distance_m=(0.5, 0.5), elevation_deg=(0.0, 0.0), roll_deg=(30.0, 30.0), tilt_deg=0.0)
    oMc = draw(shell, np.random.default_rng(3))
    assert np.allclose(oMc[:3, 3], DESIRED[:3, 3], atol=1e-12)  # straight in front, 0.5 m
    angle = math.degrees(math.atan2(DESIRED[:3, 1] @ oMc[:3, 0], DESIRED[:3, 0] @ oMc[:3, 0]))
    assert angle == pytest.approx(30.0)


# -- the redraw rule -----------------------------------------------------------------------------
def _first_valid(dist, seed, need=4):
    """Replay the stream: the index (1-based) of its first draw seeing ``need`` points."""
    rng = np.random.default_rng(seed)
    for i in range(1, 1000):
        if points_in_view(draw(dist, rng), POINTS, K, 0.0) >= need:
            return i
    raise AssertionError("no valid draw")


def test_a_start_that_does_not_see_every_point_is_drawn_again_and_counted():
    wide = StartBox(position_m=(0.3, 0.3, 0.3), rpy_deg=(40.0, 40.0, 40.0))  # most draws fail
    attempts = []
    for seed in range(20):
        oMc, n = draw_valid(wide, np.random.default_rng(seed), start_oMc=TABLE1, desired_oMc=DESIRED,
                            points_o=POINTS, intrinsics=K, max_attempts=500)
        assert sees_every_point(oMc, POINTS, K, 0.0)
        assert n == _first_valid(wide, seed)
        attempts.append(n)
    assert max(attempts) > 1


def test_min_visible_and_accept_count_against_the_attempts():
    box = StartBox()
    rng = np.random.default_rng(4)
    calls = []

    def accept(oMc):  # an arm refusing the first two reachable-looking starts
        calls.append(oMc)
        return len(calls) > 2

    _, n = draw_valid(box, rng, start_oMc=TABLE1, desired_oMc=DESIRED, points_o=POINTS,
                      intrinsics=K, accept=accept)
    assert n == 3 and len(calls) == 3
    # Table 2's start sees two points: refused by "every point", taken with min_visible = 2
    table2 = poses.pose_from_xyz_rpy((0.6, -0.41, -0.5), (5.0, 40.0, -5.0))
    zero = StartBox((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    kw = dict(start_oMc=table2, desired_oMc=DESIRED, points_o=POINTS, intrinsics=K, max_attempts=3)
    with pytest.raises(StartError, match="in 3 draws sees every target point"):
        draw_valid(zero, np.random.default_rng(0), **kw)
    assert draw_valid(zero, np.random.default_rng(0), min_visible=2, **kw)[1] == 1


def test_the_margin_shrinks_the_image():
    shell = StartShell(distance_m=(0.3, 0.3), elevation_deg=(0.0, 0.0), roll_deg=(0.0, 0.0), tilt_deg=0.0)
    oMc = draw(shell, np.random.default_rng(0))  # the square 0.3 m away: corners ~193 px off centre
    assert sees_every_point(oMc, POINTS, K, 0.0) and not sees_every_point(oMc, POINTS, K, 60.0)


# -- the [start] keys -----------------------------------------------------------------------------
def test_start_keys_validate_into_the_dataclasses_and_round_trip():
    from vsrl.servo.config import to_toml

    cfg = load_text('[start]\ndistribution = "shell"\nmargin_px = 5\n[start.shell]\ntilt_deg = 2\n')
    assert cfg.start.shape == StartShell(tilt_deg=2.0) and cfg.start.margin_px == 5.0
    assert load_text(to_toml(cfg)) == cfg
    # a table may be left out (its defaults); --set works like any key
    assert load_text("", overrides=['start.distribution="box"']).start.shape == StartBox()
    cfg = load_text("", overrides=["start.distribution=box", "start.box.position_m=[0.1, 0.0, 0.0]"])
    assert cfg.start.box.position_m == (0.1, 0.0, 0.0)
    # "none" ignores (and drops) the tables: the off switch of a task with a distribution
    off = load_text((TASKS / "table1_near.toml").read_text(), overrides=['start.distribution="none"'])
    assert off.start.box is None and "[start.box]" not in to_toml(off)
    assert load_text("").start.distribution == "none" and load_text("").start.shape is None


@pytest.mark.parametrize("text, key", [
    ('distribution = "cube"', "start.distribution"),
    ("margin_px = -1.0", "start.margin_px"),
    ("max_attempts = 0", "start.max_attempts"),
    ("min_visible = 0", "start.min_visible"),
    ('distribution = "box"\n[start.box]\nposition_m = [-0.1, 0.0, 0.0]', "start.box.position_m"),
    ('distribution = "box"\n[start.box]\nrpy_deg = [1.0, 2.0]', "start.box.rpy_deg"),
    ('distribution = "box"\n[start.box]\nwidth = 1.0', "start.box.width"),
    ('distribution = "shell"\n[start.shell]\nelevation_deg = [20.0, 10.0]', "start.shell.elevation_deg"),
    ('distribution = "shell"\n[start.shell]\ndistance_m = [0.4, nan]', "start.shell.distance_m"),
    ('distribution = "shell"\n[start.shell]\ntilt_deg = 60.0', "start.shell.tilt_deg"),
    ('distribution = "shell"\n[start.box]\nposition_m = [0.1, 0.1, 0.1]', "start.box"),
])
def test_bad_start_values_name_their_key(text, key):
    with pytest.raises(ConfigError) as err:
        load_text(f"[start]\n{text}\n", "bad.toml")
    assert err.value.source == "bad.toml" and err.value.key == key, str(err.value)


# -- ServoEnv.reset ---------------------------------------------------------------------------------
def test_the_same_seed_gives_the_same_start_and_none_keeps_the_stream_going():
    a, b = env_of(task="wide"), env_of(task="wide")
    with a, b:
        s3 = a.reset(seed=3).camera_pose
        nxt = a.reset().camera_pose
        assert np.array_equal(b.reset(seed=3).camera_pose, s3)
        assert np.array_equal(b.reset().camera_pose, nxt)  # the next start of the same stream
        assert not np.allclose(nxt, s3)
        assert not np.allclose(a.reset(seed=4).camera_pose, s3)
        assert np.array_equal(a.reset(seed=3).camera_pose, s3)
        assert np.allclose(a.start_pose, s3, atol=1e-9)
        xyz, rpy = a.start_xyz_rpy
        assert np.allclose(poses.pose_from_xyz_rpy(xyz, rpy), a.start_pose, atol=1e-12)


def test_without_a_distribution_the_start_and_the_other_streams_are_todays():
    text = '[disturbances]\nnoise_sigma_px = 2.0\n[features]\ndrop_probability = 0.2\n'
    plain = env_of(text, FREE)
    off = env_of(text + '[start]\ndistribution = "none"\n[start.box]\nposition_m = [0.1, 0.1, 0.1]\n', FREE)
    boxed = env_of(text + '[start]\ndistribution = "box"\n', FREE)
    with plain, off, boxed:
        nominal = poses.pose_from_xyz_rpy(plain.config.start.position, plain.config.start.rpy_deg)
        for seed in (0, 7):
            p, o = plain.reset(seed=seed), off.reset(seed=seed)
            assert np.array_equal(p.camera_pose, o.camera_pose) and np.array_equal(p.features.uv, o.features.uv)
            assert np.allclose(plain.start_pose, nominal) and plain.start_attempts == 1
            boxed.reset(seed=seed)
            # the draw has its own stream: the noise and drop streams are where they were
            for e in (off, boxed):
                assert e.features.noise.rng.bit_generator.state == plain.features.noise.rng.bit_generator.state
                assert e._drop_rng.bit_generator.state == plain._drop_rng.bit_generator.state
            # the goal was measured at the desired pose either way
            assert np.array_equal(boxed.uv_desired, plain.uv_desired)
            assert not np.allclose(boxed.start_pose, nominal)


def test_no_valid_start_in_max_attempts_is_a_config_error():
    # looking away from the target: no draw of a 1 deg box can see it
    env = env_of("[start]\nrpy_deg = [180.0, 0.0, 0.0]\ndistribution = \"box\"\nmax_attempts = 7\n"
                 "[start.box]\nrpy_deg = [1.0, 1.0, 1.0]\n", FREE)
    with env, pytest.raises(ConfigError, match="in 7 draws sees every target point") as err:
        env.reset(seed=0)
    assert err.value.key == "start.max_attempts"


def test_an_unreachable_start_of_the_arm_is_drawn_again():
    env = env_of(task="table1_near")
    with env:
        plant, real_reset, refused = env.task.plant, env.task.plant.reset, []

        def reset(physics, wMc):  # the IK fails for the first two draws
            if len(refused) < 2:
                refused.append(wMc)
                raise PlantError("unreachable (test)")
            real_reset(physics, wMc)

        plant.reset = reset
        obs = env.reset(seed=5)
        assert env.start_attempts == 3 and len(refused) == 2
        assert np.allclose(obs.camera_pose, env.start_pose, atol=1e-6)
        plant.reset = lambda physics, wMc: (_ for _ in ()).throw(PlantError("never (test)"))
        with pytest.raises(ConfigError, match=r"\(9\d draws seeing enough points were out of the plant's reach\)"):
            env.reset(seed=6)


def test_an_arm_episode_of_table2_near_starts_at_the_drawn_pose():
    env = env_of(task="table2_near")
    with env:
        seen = set()
        for seed in (1, 2, 3):
            obs = env.reset(seed=seed)
            dp, dr = poses.pose_error(obs.camera_pose, env.start_pose)
            assert dp < 1e-6 and dr < 1e-4, (dp, dr)
            assert obs.features.n_visible >= 1  # the task's min_visible
            table2 = poses.pose_from_xyz_rpy(env.config.start.position, env.config.start.rpy_deg)
            xyz, rpy = env.start_xyz_rpy
            assert np.all(np.abs(xyz - table2[:3, 3]) <= 0.05 + 1e-9)
            assert np.all(np.abs(rpy - np.array(env.config.start.rpy_deg)) <= 5.0 + 1e-6)
            seen.add(tuple(np.round(xyz, 9)))
        assert len(seen) == 3


def test_the_run_summary_records_the_start_used():
    from vsrl.servo import task_run
    from vsrl.servo.build import build_episode

    cfg = load_text((TASKS / "wide.toml").read_text(), str(TASKS / "wide.toml"),
                    ['run.rerun="off"', "run.seed=2", "controller.max_iterations=3"])
    ep = build_episode(cfg, str(TASKS / "wide.toml"))
    try:
        summary = task_run.servo(ep).summary
        env = ServoEnv(cfg, "<again>")
        with env:
            env.reset(seed=2)
            xyz, rpy = env.start_xyz_rpy
    finally:
        ep.close()
    assert summary["start_distribution"] == "shell" and summary["start_attempts"] >= 1
    assert summary["start_xyz_o"] == pytest.approx(list(xyz), abs=1e-12)
    assert summary["start_rpy_deg_o"] == pytest.approx(list(rpy), abs=1e-9)
