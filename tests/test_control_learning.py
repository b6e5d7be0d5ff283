"""Online learning on the grid world alone (Algorithm 1 with the hold rule of nnrl.py).

Image-motion model of the test, at the production speed of the paper's clock: an action
is held for one control iteration of DT = 1 s at 1 deg/s, so it turns the camera 1 deg,
and the feature moves by the rotation columns of its pixel interaction matrix (Eq 12,
depth-free): about 10 px, half a 20 px cell, near the image centre (+wx down, +wy left).
"""

import functools
import math

import numpy as np
import pytest
import torch

from vsrl.control import (ActionSet, AgentConfig, Area, Grid, NNQLearning, NNRLConfig, NNRLController,
                          NNSarsa, QNetConfig, QNetwork, SampleDatabase, ServoObservation)
from vsrl.vision import Intrinsics, pixel_interaction_matrix

DT = 1.0  # [s] one control iteration on the paper's clock
GRID = Grid(640, 480, 20)
INTR = Intrinsics(600.0, 600.0, 319.5, 239.5, 640, 480)
ACTIONS = ActionSet("angular", math.radians(1.0))  # 1 deg/s: 1 deg per iteration
MAX_IT = 4000


def make_agent(agent_cls, seed, epsilon=0.1):
    net = QNetwork(GRID.shape, 4, QNetConfig(), torch.Generator().manual_seed(seed))
    return agent_cls(net, SampleDatabase(grid_shape=GRID.shape), AgentConfig(epsilon=epsilon),
                     np.random.default_rng(seed))


def flow(p, twist):
    """Pixel velocity (2,) of a feature at p under the rotation part of ``twist``: the rotation
    columns of Eq 12 (depth-free), written out because this runs ~10^5 times per test."""
    x, y = (p[0] - INTR.u0) / INTR.fu, (p[1] - INTR.v0) / INTR.fv
    wx, wy, wz = twist[3:]
    return np.array([INTR.fu * (x * y * wx - (1 + x * x) * wy + y * wz),
                     INTR.fv * ((1 + y * y) * wx - x * y * wy - x * wz)])


def move(p, twist):
    """The feature's pixel after one iteration of ``twist``, kept on the image."""
    return np.clip(p + flow(p, twist) * DT, 0.0, [GRID.width_px - 1, GRID.height_px - 1])


def test_motion_model_is_eq12_and_one_action_moves_half_a_cell_near_the_centre():
    rng = np.random.default_rng(0)
    for p in rng.uniform([0, 0], [639, 479], size=(5, 2)):
        w = rng.normal(size=6)
        L = pixel_interaction_matrix(p[None, :], np.ones(1), INTR)
        np.testing.assert_allclose(flow(p, w), L[:, 3:] @ w[3:], rtol=1e-12)
    p = np.array([319.5, 239.5])
    steps = np.array([move(p, ACTIONS.twist(a)) - p for a in range(4)])
    axes = np.array([[0, 1], [0, -1], [-1, 0], [1, 0]])  # +wx down, -wx up, +wy left, -wy right
    np.testing.assert_allclose(steps, 600.0 * math.radians(1.0) * axes, atol=1e-9)
    assert 0.4 * GRID.cell_px < np.abs(steps).max() < 0.6 * GRID.cell_px


def episode(ctl, p, area):
    """Iterations until the feature's cell is in ``area`` (MAX_IT if never)."""
    ctl.reset()
    for k in range(MAX_IT):
        out = ctl.compute(ServoObservation(p[None, :], [True], [1.0]), area)
        if out.reason == "in area":
            return k
        p = move(p, out.twist)
    return MAX_IT


def train_gridworld(agent, area, episodes, seed):
    ctl = NNRLController(agent, GRID, area, ACTIONS)
    rng = np.random.default_rng(seed)
    return sum(episode(ctl, rng.uniform([0, 0], [639, 479]), area) for _ in range(episodes))


def shortest(p, area):
    """Iterations of a straight path from pixel p into ``area`` at the slowest action step
    (600 px * 1 deg, the step at the image centre; it only grows off-centre)."""
    u0, v0, u1, v1 = area.pixel_rect(GRID)
    du = max(u0 - p[0], 0.0, p[0] - (u1 - 1e-9))
    dv = max(v0 - p[1], 0.0, p[1] - (v1 - 1e-9))
    step = 600.0 * math.radians(1.0)
    return math.ceil(du / step) + math.ceil(dv / step)


STARTS = np.random.default_rng(7).uniform([0, 0], [639, 479], size=(20, 2))


@functools.cache
def random_baseline(area):
    """Iterations from each of STARTS under uniformly random actions (no learning)."""
    random_ = NNRLController(make_agent(NNQLearning, seed=1, epsilon=0.999999), GRID, area, ACTIONS,
                             NNRLConfig(learn=False))
    return np.array([episode(random_, s, area) for s in STARTS])


@pytest.mark.parametrize("agent_cls", [NNQLearning, NNSarsa])
def test_greedy_policy_after_online_training_beats_random(agent_cls):
    area = Area((16, 12), (5, 5))
    agent = make_agent(agent_cls, seed=0)
    # 20 episodes: with 10, SARSA's greedy policy still pushes into the image border from 1-5
    # of the 20 starts for some seeds (seeds 1, 2 here; also at the old 4 px per iteration)
    train_its = train_gridworld(agent, area, episodes=20, seed=100)
    greedy = NNRLController(agent, GRID, area, ACTIONS, NNRLConfig(explore=False, learn=False))
    g = np.array([episode(greedy, s, area) for s in STARTS])
    r = random_baseline(area)
    best = np.array([shortest(s, area) for s in STARTS])
    direct = np.mean(g <= 1.5 * best + 2)
    print(f"\n{agent_cls.__name__}: trained {train_its} it; greedy mean {g.mean():.0f} "
          f"(median {np.median(g):.0f}, {np.sum(g == MAX_IT)} capped, {direct:.0%} direct; "
          f"straight path mean {best.mean():.0f}), random mean {r.mean():.0f}")
    assert g.mean() < 0.5 * r.mean()
    assert np.median(g) < np.median(r)
    assert direct >= 0.8  # near the straight path from most starts
