"""Online learning on the grid world alone (Algorithm 1 with the hold rule of nnrl.py).

Image-motion model of the test: one iteration of action +wx moves the feature down by
``SPEED`` px, +wy moves it left (the signs of the interaction matrix near the image
centre). SPEED = 4 px (10x the paper's 0.4 px at 1 deg/s) keeps the test short: the
hold rule makes the decisions per cell the same, only the iterations per cell change.
"""

import math

import numpy as np
import pytest
import torch

from vsrl.control import (ActionSet, AgentConfig, Area, Grid, NNQLearning, NNRLConfig, NNRLController,
                          NNSarsa, QNetConfig, QNetwork, SampleDatabase, ServoObservation)



SPEED = 4.0
GRID = Grid(640, 480, 20)
ACTIONS = ActionSet("angular", math.radians(1.0))
MAX_IT = 4000


def make_agent(agent_cls, seed, epsilon=0.1):
    net = QNetwork(GRID.shape, 4, QNetConfig(), torch.Generator().manual_seed(seed))
    return agent_cls(net, SampleDatabase(grid_shape=GRID.shape), AgentConfig(epsilon=epsilon),
                     np.random.default_rng(seed))


def move(p, twist):
    step = np.array([-twist[4], twist[3]]) / ACTIONS.magnitude[0] * SPEED
    return np.clip(p + step, 0.0, [GRID.width_px - 1, GRID.height_px - 1])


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


@pytest.mark.parametrize("agent_cls", [NNQLearning, NNSarsa])
def test_greedy_policy_after_online_training_beats_random(agent_cls):
    area = Area((16, 12), (5, 5))
    agent = make_agent(agent_cls, seed=0)
    train_its = train_gridworld(agent, area, episodes=10, seed=100)
    greedy = NNRLController(agent, GRID, area, ACTIONS, NNRLConfig(explore=False, learn=False))
    random_ = NNRLController(make_agent(agent_cls, seed=1, epsilon=0.999999), GRID, area, ACTIONS,
                             NNRLConfig(learn=False))
    starts = np.random.default_rng(7).uniform([0, 0], [639, 479], size=(20, 2))
    g = np.array([episode(greedy, s, area) for s in starts])
    r = np.array([episode(random_, s, area) for s in starts])
    print(f"\n{agent_cls.__name__}: trained {train_its} it; greedy mean {g.mean():.0f} "
          f"(median {np.median(g):.0f}, {np.sum(g == MAX_IT)} capped), random mean {r.mean():.0f}")
    assert g.mean() < 0.5 * r.mean()
    assert np.median(g) < np.median(r)
