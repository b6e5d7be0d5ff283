"""Deep-RL baselines (vsrl.train, vsrl.rl.policy_file) and the policy controller (vsrl.rl.policy_controller):
DQN beats a random policy at reaching area 1, saved policies reload in plain torch
(weights_only) and drive vsrl.run with the SB3 model's own deterministic actions, and bad
policy files exit 2 naming the file."""

import csv
import json
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from vsrl import run as vsrl_run
from vsrl.rl import training as train
from vsrl.rl import policy_file as policies
from vsrl.control import ServoObservation
from vsrl.rl import observation_encoding as observations

REPO = Path(__file__).resolve().parents[1]
TASK = REPO / "tasks" / "6_1_1_ideal_qlearning.toml"
FAST = ['scene.plant="free"', 'features.source="exact"']
DQN_ENV = dict(observation="grid", action="discrete", reward="eq18", goal="area1")
EPISODE_STEPS = 60
# The tests of the one trained DQN (a module fixture) stay on one pytest-xdist worker.
DQN_GROUP = pytest.mark.xdist_group("dqn")


@pytest.fixture(scope="module")
def dqn(tmp_path_factory):
    """A DQN trained on the grid state toward area 1 from the Table 1 start, saved."""
    torch.set_num_threads(1)
    t0 = time.perf_counter()
    model, env, episodes, wall = train.train("dqn", TASK, steps=6000, seed=0, overrides=FAST,
                                             env_kwargs=DQN_ENV, episode_steps=EPISODE_STEPS)
    out = tmp_path_factory.mktemp("dqn")
    path = policies.save(out / "policy.json", model, "dqn",
                         {"env": {**DQN_ENV, "max_steps": EPISODE_STEPS},
                          "task": {"name": "6_1_1_ideal_qlearning", "file": str(TASK), "overrides": FAST},
                          "action_map": env.unwrapped.actions.describe()})
    yield model, env, path, time.perf_counter() - t0
    env.close()


def _successes(env, act, episodes=10):
    wins = 0
    for k in range(episodes):
        obs, _ = env.reset(seed=k)
        done = False
        while not done:
            obs, _, term, trunc, info = env.step(act(obs))
            done = term or trunc
        wins += info["is_success"]
    return wins


@DQN_GROUP
def test_dqn_reaches_area1_more_often_than_a_random_policy(dqn):
    model, env, _, seconds = dqn  # training time is printed, not judged (it follows the machine)
    trained = _successes(env, lambda o: model.predict(o, deterministic=True)[0])
    env.action_space.seed(0)
    random = _successes(env, lambda o: env.action_space.sample())
    print(f"DQN {trained}/10, random {random}/10, training {seconds:.1f} s")
    assert trained > random


@DQN_GROUP
def test_saved_policy_reloads_with_weights_only_and_matches_sb3(dqn):
    model, _, path, _ = dqn
    state = torch.load(policies.weights_path(path), weights_only=True)
    assert all(isinstance(v, torch.Tensor) for v in state.values())
    desc, net = policies.load(path)
    assert desc["algorithm"] == "dqn" and desc["network"]["hidden"] == [64, 64]
    assert desc["observation_space"]["shape"] == [3] and desc["action_space"] == {"type": "discrete", "n": 4}
    x = np.random.default_rng(0).uniform(0, 1, size=(200, 3)).astype(np.float32)
    with torch.no_grad():
        q_sb3 = model.q_net(torch.as_tensor(x)).numpy()
    q_mine = np.stack([net.outputs(o) for o in x])
    # One batch of 200 against 200 one-row passes: the float32 kernels sum the 64-long dot
    # products in an order that depends on the batch shape and the CPU's vector width (AVX2
    # and AVX-512 differ), so equal weights give outputs that differ by a few ulp of their
    # magnitude (2.9e-6 seen near 30, where one ulp is 1.9e-6). A length-n float32 dot product
    # is exact to n * eps times its magnitude; a wrong weight would move the outputs by O(1).
    tol = 64 * np.finfo(np.float32).eps * np.abs(q_sb3).max()
    np.testing.assert_allclose(q_mine, q_sb3, rtol=0, atol=tol)
    # Greedy actions agree wherever the best Q-value leads the next by more than that error
    # (a closer pair may legitimately flip); nearly all random inputs are such.
    top2 = np.sort(q_sb3, axis=1)[:, -2:]
    clear = top2[:, 1] - top2[:, 0] > 2 * tol
    assert clear.sum() >= 0.9 * len(x)
    assert ([net.act(o) for o in x[clear]]
            == [int(model.predict(o, deterministic=True)[0]) for o in x[clear]])


@DQN_GROUP
def test_vsrl_run_with_the_policy_takes_the_sb3_models_actions(dqn, tmp_path):
    model, env, path, _ = dqn
    out = tmp_path / "run"
    code = vsrl_run.main([str(TASK), "--set", 'controller.kind="policy"',
                          "--set", f'controller.policy="{path}"', *sum((["--set", o] for o in FAST), []),
                          "--rerun", "off", "--no-figures", "--quiet", "--max-iterations", "30",
                          "--out", str(out)])
    assert code in (0, 3)
    rows = list(csv.DictReader((out / "trajectory.csv").open()))
    assert len(rows) == 30 and {r["controller"] for r in rows} == {"policy"}
    servo = env.unwrapped.servo
    for r in rows:
        uv = np.array([[float(r[f"u{k}"]), float(r[f"v{k}"])] for k in range(4)])
        vis = np.array([r[f"vis{k}"] == "1" for k in range(4)])
        obs = ServoObservation(uv=uv, visible=vis, depth=np.ones(4))
        x = observations.encode_grid(obs, servo.uv_desired, servo.grid, servo.tracked_index)
        assert int(r["action"]) == int(model.predict(x, deterministic=True)[0])
    assert json.loads((out / "summary.json").read_text())["controller"] == "policy"


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_twist_policies_save_load_and_run(algo, tmp_path):
    out = tmp_path / algo
    code = train.main([algo, str(TASK), "--steps", "600", "--out", str(out), "--episode-steps", "50",
                       "--quiet", *sum((["--set", o] for o in FAST), [])])
    assert code == 0
    for name in ("policy.json", "policy.pt", "curves.png", "episodes.csv"):
        assert (out / name).is_file(), name
    desc, net = policies.load(out / "policy.json")
    assert desc["env"]["action"] == "twist" and desc["action_space"]["shape"] == [6]
    # The same deterministic action as SB3's predict (rebuilt from the saved SB3 state).
    from vsrl.rl.gym_env import ServoGymEnv

    env = ServoGymEnv(TASK, FAST, observation="features", action="twist", reward="dense", max_steps=50)
    model = train.make_model(algo, env, 0)
    _, state = policies.describe_sb3(model, algo)
    net2 = policies.PolicyNet.from_description(desc)
    net2.load_state_dict(state)
    x = np.stack([env.observation_space.sample() for _ in range(50)])
    np.testing.assert_allclose(np.stack([net2.act(o) for o in x]),
                               np.stack([model.predict(o, deterministic=True)[0] for o in x]), atol=1e-5)
    env.close()
    run_out = tmp_path / "run"
    code = vsrl_run.main([str(TASK), "--set", 'controller.kind="policy"', "--set",
                          f'controller.policy="{out / "policy.json"}"', *sum((["--set", o] for o in FAST), []),
                          "--rerun", "off", "--no-figures", "--quiet", "--max-iterations", "10",
                          "--out", str(run_out)])
    assert code in (0, 3)


@DQN_GROUP
def test_bad_policy_files_exit_2_naming_the_file(dqn, tmp_path, capsys):
    _, _, path, _ = dqn
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "policy.json").write_text(Path(path).read_text())
    (bad / "policy.pt").write_bytes(policies.weights_path(path).read_bytes()[:300])  # truncated
    (tmp_path / "garbage.json").write_text("{not json")

    def run(policy):
        return vsrl_run.main([str(TASK), "--set", 'controller.kind="policy"', "--set",
                              f'controller.policy="{policy}"', *sum((["--set", o] for o in FAST), []),
                              "--rerun", "off", "--no-figures", "--quiet", "--out", str(tmp_path / "out")])

    for policy, named in ((bad / "policy.json", bad / "policy.pt"), (tmp_path / "garbage.json", tmp_path / "garbage.json"),
                          (tmp_path / "missing.json", tmp_path / "missing.json")):
        assert run(policy) == 2
        err = capsys.readouterr().err
        assert str(named.name) in err and "controller.policy" in err, err


def test_train_cli_bad_input_exits_2(tmp_path, capsys):
    assert train.main(["dqn", str(TASK), "--steps", "10", "--out", str(tmp_path),
                       "--set", "scene.no_such_key=1"]) == 2
    assert "no_such_key" in capsys.readouterr().err
    assert train.main(["dqn", str(tmp_path / "missing.toml"), "--out", str(tmp_path)]) == 2
    assert "missing.toml" in capsys.readouterr().err


def test_policy_kind_builds_a_controller_of_the_protocol_and_the_shipped_policy_centres(make_episode):
    """policies/dqn_table1.json (resolved against the repository) is a Controller, learns
    nothing, and takes the Table 1 start into area 1 as the paper's step 1 does."""
    from vsrl.control import Controller
    from vsrl.servo.episode import run_episode

    ep = make_episode(*FAST, 'controller.kind="policy"', 'controller.policy="policies/dqn_table1.json"',
                      "controller.max_iterations=25", task=TASK.stem)
    assert isinstance(ep.controller, Controller) and ep.controller.learner is None
    traj = run_episode(ep.env, ep.controller).trajectory.arrays()
    cells = [tuple(map(int, s)) for s in traj["state"]]
    reached = [k for k, c in enumerate(cells) if ep.env.area1.contains(c)]
    assert reached and reached[0] <= 20, cells


# -- stopping and resuming (issue 24.5) -------------------------------------------------------
def _train_cmd(*extra):
    import sys

    return [sys.executable, "-m", "vsrl.train", *extra]


def test_sigint_mid_training_exits_3_with_outputs_and_resume_adds_up(tmp_path):
    """A run of a million steps (minutes) gets SIGINT once it trains: it must stop within the
    timeout (an ignored signal fails here), exit 3 and leave a loadable policy, the curves, the
    episode log and the checkpoint; --resume then carries the counter and the log on."""
    import signal
    import subprocess

    out = tmp_path / "run"
    proc = subprocess.Popen(_train_cmd("dqn", str(TASK), "--steps", "1000000", "--episode-steps",
                                       str(EPISODE_STEPS), "--out", str(out), "--quiet",
                                       *sum((["--set", o] for o in FAST), [])),
                            cwd=REPO, stderr=subprocess.PIPE, text=True)
    try:
        line = "start"
        while line and "Ctrl-C" not in line:  # printed once the stop handler is installed
            line = proc.stderr.readline()
        assert line, "the training ended before it started"
        time.sleep(1.0)  # into the training loop
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=90)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 3, err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "interrupted" and summary["exit_code"] == 3
    stopped_at = summary["steps"]
    assert 0 < stopped_at < 1_000_000
    desc, net = policies.load(out / "policy.json")
    assert desc["training"]["status"] == "interrupted" and desc["training"]["steps"] == stopped_at
    assert (out / "curves.png").stat().st_size > 0 and (out / "logs" / "checkpoint.pt").is_file()
    before = list(csv.DictReader((out / "episodes.csv").open()))
    assert all(int(r["step"]) <= stopped_at for r in before)
    assert "--resume" in err

    code = train.main(["dqn", "--resume", str(out), "--steps", str(stopped_at + 300), "--quiet"])
    assert code == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "done" and summary["steps"] == stopped_at + 300
    assert [s["steps"] for s in summary["segments"]] == [[0, stopped_at], [stopped_at, stopped_at + 300]]
    after = list(csv.DictReader((out / "episodes.csv").open()))
    assert after[:len(before)] == before and len(after) > len(before)  # appended, not restarted
    steps = [int(r["step"]) for r in after]
    assert steps == sorted(steps) and steps[-1] <= stopped_at + 300 and steps[len(before)] > stopped_at
    desc, _ = policies.load(out / "policy.json")
    assert desc["training"]["steps"] == stopped_at + 300 and desc["env"]["max_steps"] == EPISODE_STEPS


def test_resume_restores_weights_optimiser_counters_and_replay_buffer(tmp_path):
    from vsrl.rl import training_stop

    model, env, _, _ = train.train("dqn", TASK, steps=700, seed=0, overrides=FAST, env_kwargs=DQN_ENV,
                                   episode_steps=EPISODE_STEPS)
    training_stop.save_checkpoint(model, tmp_path)
    fresh = train.make_model("dqn", env, 1)
    facts = training_stop.load_checkpoint(fresh, tmp_path)
    assert facts["counters"]["num_timesteps"] == fresh.num_timesteps == 700
    assert fresh._n_updates == model._n_updates > 0
    for k, v in model.policy.state_dict().items():
        assert torch.equal(v, fresh.policy.state_dict()[k]), k
    opt_a, opt_b = model.policy.optimizer.state_dict(), fresh.policy.optimizer.state_dict()
    assert opt_a["state"].keys() == opt_b["state"].keys() and opt_a["state"]
    assert all(torch.equal(opt_a["state"][k]["exp_avg"], opt_b["state"][k]["exp_avg"]) for k in opt_a["state"])
    np.testing.assert_array_equal(fresh.replay_buffer.observations, model.replay_buffer.observations)
    assert fresh.replay_buffer.pos == model.replay_buffer.pos
    # A checkpoint of another algorithm, or a damaged one, names its file.
    with pytest.raises(training_stop.CheckpointError, match="checkpoint.json"):
        training_stop.load_checkpoint(train.make_model("ppo", ServoGymEnv_twist(), 0), tmp_path)
    (tmp_path / "checkpoint.pt").write_bytes(b"garbage")
    with pytest.raises(training_stop.CheckpointError, match="checkpoint.pt"):
        training_stop.load_checkpoint(train.make_model("dqn", env, 0), tmp_path)
    env.close()


def ServoGymEnv_twist():
    from vsrl.rl.gym_env import ServoGymEnv

    return ServoGymEnv(TASK, FAST, observation="features", action="twist", reward="dense", max_steps=50)


def test_a_requested_stop_ends_learn_at_once():
    from vsrl.rl.training_stop import GracefulStop

    stop = GracefulStop()
    stop.request()
    model, env, _, _ = train.train("dqn", TASK, steps=50_000, seed=0, overrides=FAST, env_kwargs=DQN_ENV,
                                   episode_steps=EPISODE_STEPS, stop=stop)
    env.close()
    assert model.num_timesteps == 1  # SB3 asks the callbacks after each environment step


def test_graceful_stop_first_signal_requests_the_second_aborts():
    import os
    import signal
    import threading

    from vsrl.rl.training_stop import GracefulStop

    if threading.current_thread() is not threading.main_thread():
        pytest.skip("signal handlers need the main thread")
    before = signal.getsignal(signal.SIGTERM)
    with GracefulStop() as stop:
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(0.05)  # the handler runs between bytecodes of the main thread
        assert stop.requested and stop.signal == "SIGTERM"
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(1.0)
        # the abort is also kept as a flag: a KeyboardInterrupt lost where the handler ran
        # (a finaliser, library code catching it) still aborts before anything is written
        assert stop.aborted
        with pytest.raises(KeyboardInterrupt):
            stop.check_abort()
    assert signal.getsignal(signal.SIGTERM) is before


def test_resume_of_a_folder_without_a_run_exits_2_naming_it(tmp_path, capsys):
    assert train.main(["dqn", "--resume", str(tmp_path), "--quiet"]) == 2
    assert str(tmp_path) in capsys.readouterr().err


def test_a_policy_on_normalised_features_runs_in_vsrl_run_as_trained(tmp_path, make_episode):
    """--observation normalised: the policy controller encodes each observation as the
    environment did (encode_normalised), so its twist is the policy's action on it."""
    from vsrl.rl.action_encoding import ActionMap

    out = tmp_path / "ppo"
    code = train.main(["ppo", str(TASK), "--steps", "300", "--out", str(out), "--episode-steps", "30",
                       "--observation", "normalised", "--quiet", *sum((["--set", o] for o in FAST), [])])
    assert code == 0
    desc, net = policies.load(out / "policy.json")
    assert desc["env"]["observation"] == "normalised"
    ep = make_episode(*FAST, 'controller.kind="policy"', f'controller.policy="{out / "policy.json"}"',
                      "controller.max_iterations=5", task=TASK.stem)
    step = ep.env.reset(seed=0)
    x = observations.encode_normalised(step.features, ep.env.uv_desired, (640, 480))
    expected = ActionMap.from_config("twist", ep.env.config).twist(net.act(x))
    np.testing.assert_allclose(ep.controller.compute(step.features).twist, expected, atol=1e-12)
