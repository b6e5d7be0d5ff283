"""Stopping and resuming the learned controllers' recipes (issue 24.5, `vsrl train --recipe`):
the first stop signal writes the policy so far, the curves, the episode log, the summary and the
resume checkpoint (exit 3); a second one aborts without writing; --resume carries the counter,
the optimiser and the episode log on to the requested total."""

import csv
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from vsrl.rl import policy_file, recipes, training

REPO = Path(__file__).resolve().parents[1]
#: One environment and short episodes: a PPO rollout is 256 steps, a few tenths of a second.
QUICK = ["--envs", "1", "--episode-steps", "40", "--quiet"]
ROLLOUT = 256


def _start(out: Path, *extra: str) -> subprocess.Popen:
    """A recipe run of a million steps (many minutes), once it learns."""
    proc = subprocess.Popen([sys.executable, "-m", "vsrl.train", "--recipe", "residual", "--steps", "1000000",
                             "--out", str(out), *QUICK, *extra], cwd=REPO, stderr=subprocess.PIPE, text=True)
    line = "start"
    while line and "Ctrl-C" not in line:  # printed when learning starts, the stop handler installed
        line = proc.stderr.readline()
    if not line:
        proc.kill()
        pytest.fail("the training ended before it started: " + proc.stderr.read())
    return proc


def _finish(proc: subprocess.Popen) -> str:
    try:
        _, err = proc.communicate(timeout=90)
    finally:
        if proc.poll() is None:
            proc.kill()
    return err


def test_sigint_mid_recipe_exits_3_with_outputs_and_resume_adds_up(tmp_path):
    out = tmp_path / "run"
    proc = _start(out)
    time.sleep(1.0)  # a few hundred steps (the outputs below are written even before the first)
    proc.send_signal(signal.SIGINT)
    err = _finish(proc)
    assert proc.returncode == 3, err
    assert f"--recipe residual --resume {out}" in err

    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "interrupted" and summary["exit_code"] == 3
    stopped_at = summary["steps"]
    assert 0 < stopped_at < 1_000_000
    desc, net = policy_file.load(out / "policy.json")  # the weights-only policy, loadable
    t = desc["training"]
    assert t["status"] == "interrupted" and t["steps"] == stopped_at and t["n_envs"] == 1
    assert desc["controller"]["kind"] == "residual" and net.act(torch.zeros(20).numpy()).shape == (6,)
    assert (out / "curves.png").stat().st_size > 0
    # the checkpoint holds the very policy written (and PPO's optimiser)
    ckpt = torch.load(out / "logs" / "checkpoint.pt", weights_only=True)
    weights = torch.load(out / "policy.pt", weights_only=True)
    assert torch.equal(ckpt["policy"]["action_net.weight"], weights["mlp.4.weight"])
    assert stopped_at < ROLLOUT or ckpt["policy.optimizer"]["state"]  # Adam's moments, once it updated
    before = list(csv.DictReader((out / "episodes.csv").open()))
    assert all(int(r["step"]) <= stopped_at for r in before)

    # Resume to a total that is not a whole number of rollouts: it ends where an uninterrupted
    # run of that --steps ends (rounded up to whole rollouts), wherever the stop fell.
    requested = stopped_at + 300
    end = -(-requested // ROLLOUT) * ROLLOUT
    assert training.main(["--recipe", "residual", "--resume", str(out), "--steps", str(requested), "--quiet"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "done" and summary["steps"] == end and summary["requested_steps"] == requested
    assert [s["steps"] for s in summary["segments"]] == [[0, stopped_at], [stopped_at, end]]
    assert summary["command"] == t["command"]  # the from-scratch command is kept
    after = list(csv.DictReader((out / "episodes.csv").open()))
    assert after[:len(before)] == before and len(after) > len(before)  # appended, not restarted
    steps = [int(r["step"]) for r in after]
    assert steps == sorted(steps) and steps[-1] <= end and steps[len(before)] > stopped_at
    desc, _ = policy_file.load(out / "policy.json")
    assert desc["training"]["steps"] == end and desc["env"]["max_steps"] == 40
    assert desc["training"]["seed"] == 0 and desc["training"]["n_envs"] == 1
    facts = json.loads((out / "logs" / "checkpoint.json").read_text())
    assert facts["counters"]["num_timesteps"] == end


def test_a_second_signal_aborts_at_once_writing_nothing(tmp_path):
    out = tmp_path / "run"
    proc = _start(out)
    time.sleep(0.2)
    # two different signals: two of the same one can arrive as one
    proc.send_signal(signal.SIGTERM)
    proc.send_signal(signal.SIGINT)
    err = _finish(proc)
    assert proc.returncode == 3, err
    assert "aborted without writing" in err
    assert not (out / "policy.json").exists() and not (out / "logs").exists()


def test_resume_restores_the_model_and_continues_the_counter(tmp_path):
    """In process: a finished 256-step run resumed to 512 starts from its weights and counter."""
    out = tmp_path / "run"
    assert recipes.main(["--recipe", "gain", "--steps", str(ROLLOUT), "--out", str(out), *QUICK]) == 0
    first = torch.load(out / "logs" / "checkpoint.pt", weights_only=True)
    # resuming to where it already is trains nothing and rewrites the same weights
    assert recipes.main(["--resume", str(out), "--quiet"]) == 0
    same = torch.load(out / "logs" / "checkpoint.pt", weights_only=True)
    assert all(torch.equal(v, same["policy"][k]) for k, v in first["policy"].items())
    assert recipes.main(["--resume", str(out), "--steps", str(2 * ROLLOUT), "--quiet"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["steps"] == 2 * ROLLOUT and summary["status"] == "done"
    moved = torch.load(out / "logs" / "checkpoint.pt", weights_only=True)
    assert not torch.equal(moved["policy"]["action_net.weight"], first["policy"]["action_net.weight"])


def test_bad_resumes_exit_2_naming_the_folder(tmp_path, capsys):
    assert recipes.main(["--resume", str(tmp_path), "--quiet"]) == 2
    assert str(tmp_path) in capsys.readouterr().err
    assert recipes.main(["--quiet"]) == 2
    assert "--recipe" in capsys.readouterr().err
    out = tmp_path / "run"
    assert recipes.main(["--recipe", "gain", "--steps", "1", *QUICK, "--out", str(out)]) == 0
    capsys.readouterr()
    assert recipes.main(["--resume", str(out), "--seed", "3"]) == 2
    assert "--seed" in capsys.readouterr().err
    assert recipes.main(["--recipe", "residual", "--resume", str(out)]) == 2
    assert "'gain'" in capsys.readouterr().err
    (out / "logs" / "checkpoint.json").write_text("{}")
    assert recipes.main(["--resume", str(out)]) == 2
    assert "checkpoint.json" in capsys.readouterr().err
