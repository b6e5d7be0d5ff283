"""The hybrid controller (Fig 3) on the kinematic camera of test_control_closed_loop."""

import math

import numpy as np
import pytest

from test_control_closed_loop import K, UV_DES, Z_DES, Camera
from test_control_learning import make_agent, train_gridworld
from vsrl.control import (IBVS, ActionSet, Area, Grid, HybridConfig, HybridController, IBVSConfig,
                          NNQLearning, NNRLConfig, NNRLController, NNSarsa)




# -- hybrid ----------------------------------------------------------------------------------
INFO_KEYS = {"controller", "delta", "step", "state", "action", "reward", "q_values", "error_norm", "done"}


def make_hybrid(agent_cls, seed, pretrain_episodes=10):
    grid = Grid(640, 480, 20)
    actions = ActionSet("angular", math.radians(1.0))
    agent = make_agent(agent_cls, seed)
    area1 = Area.around(grid, UV_DES[0], (7, 7))
    area2 = Area.around(grid, UV_DES[0], (3, 3))
    # Warm start, as from a saved network: a net from scratch first pushes the pattern
    # out of view (its near-linear initial Q prefers one action everywhere).
    train_gridworld(agent, area1, pretrain_episodes, seed=200 + seed)
    nnrl = NNRLController(agent, grid, area1, actions, NNRLConfig(), uv_desired=UV_DES)
    ibvs = IBVS(IBVSConfig(lam=0.008), K, UV_DES, Z_DES)
    return HybridController(nnrl, ibvs, area1, area2, HybridConfig(tolerance_px=5.0)), area1


@pytest.mark.parametrize("agent_cls", [NNQLearning, NNSarsa])
def test_hybrid_centres_with_nnrl_then_converges(agent_cls):
    hybrid, area1 = make_hybrid(agent_cls, seed=0)
    # rotated about y: all four points visible, point 0 ~5 cells right of area 1
    cam = Camera([0.0, 0.0, -0.3], [0.0, -14.0, 0.0])
    obs = cam.observe()
    assert obs.visible.all()
    assert area1.distance(hybrid.nnrl.tracked_cell(obs)) >= 3
    log = []
    for it in range(4000):
        out = hybrid.compute(obs)
        assert INFO_KEYS <= out.info.keys()
        assert out.info["q_values"].shape == (4,)
        log.append(out.info)
        if out.info["done"]:
            break
        if out.info["controller"] == "nnrl":
            assert out.info["delta"] == 1 and out.info["action"] >= 0 or out.reason
            # switched, not blended: a single angular component
            assert np.count_nonzero(out.twist) <= 1
        else:
            assert out.info["action"] == -1 and out.info["delta"] == 0
        cam.apply(out.twist, 0.04)
        obs = cam.observe()
    steps = [i["step"] for i in log]
    ctrl = [i["controller"] for i in log]
    assert log[-1]["done"] and log[-1]["error_norm"] < 5.0
    assert steps[0] == 1 and ctrl[0] == "nnrl"
    first2 = steps.index(2)
    assert all(c == "nnrl" for c in ctrl[:first2])
    assert "ibvs" in ctrl[first2:]
    rewards = [i["reward"] for i in log if not math.isnan(i["reward"])]
    assert rewards and set(rewards) <= {100.0, 30.0, -30.0, 0.0}
    print(f"\n{agent_cls.__name__}: step 1 took {first2} iterations, done after {len(log)}, "
          f"NN-RL in step 2: {sum(c == 'nnrl' for c in ctrl[first2:])}")
