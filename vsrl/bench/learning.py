"""Learning-cost benchmark: one database update (Eq 17 insert) plus one training pass
(regression targets + `epochs` full-batch steps) on a full 550-sample database, with the
torch network of the controllers, as a share of one full control iteration.

A hand-written numpy forward/backward of the same 3-15-1 tanh net (plain SGD) is timed next
to torch with plain SGD as a reference ratio of framework overhead.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .common import DEFAULT_TASK, fill_database, load_task, machine, prepare_process
from .numpy_qnet import NumpyQNet
from .timing import time_calls


@dataclass
class LearningReport:
    """Medians [ms]; `iteration_ms` is the full control iteration the shares refer to."""

    update_ms: float
    train_ms: float
    torch_sgd_fit_ms: float
    numpy_sgd_fit_ms: float
    iteration_ms: float
    iteration_source: str
    samples: int
    epochs: int
    optimizer: str

    def format(self) -> str:
        both = self.update_ms + self.train_ms
        return "\n".join([
            f"learning benchmark: database of {self.samples} samples, {self.epochs} epochs, "
            f"optimizer {self.optimizer}",
            f"machine: {machine()}",
            f"database update (Eq 17 insert)      {self.update_ms:8.3f} ms",
            f"training pass (targets + fit)       {self.train_ms:8.3f} ms",
            f"update + training                   {both:8.3f} ms",
            f"full iteration ({self.iteration_source}) {self.iteration_ms:8.3f} ms",
            f"share of the full iteration         {100 * both / self.iteration_ms:8.1f} %",
            f"reference, fit only ({self.epochs} epochs, plain SGD): torch {self.torch_sgd_fit_ms:.3f} ms, "
            f"numpy {self.numpy_sgd_fit_ms:.3f} ms, torch / numpy = "
            f"{self.torch_sgd_fit_ms / self.numpy_sgd_fit_ms:.2f}",
        ])


def make_agent(cfg, optimizer: str | None = None, seed: int = 0):
    """The task's NN-RL agent (network, database, algorithm) with a full database."""
    import torch

    from vsrl import control as ctl

    rl = cfg.rl
    grid = ctl.Grid(cfg.scene.width, cfg.scene.height, rl.cell_px)
    n_actions = ctl.ActionSet(kind=rl.actions, magnitude=rl.magnitude).n
    net = rl.network
    qnet = ctl.QNetwork(grid.shape, n_actions,
                        ctl.QNetConfig(hidden=net.hidden, optimizer=optimizer or net.optimizer,
                                       lr=net.lr, epochs=net.epochs),
                        torch.Generator().manual_seed(seed))
    db = rl.database
    database = ctl.SampleDatabase(capacity=db.capacity, threshold=db.threshold, w_e1=db.weights[0],
                                  w_e2=db.weights[1], w_e3=db.weights[2], grid_shape=grid.shape,
                                  n_actions=n_actions)
    rng = np.random.default_rng(seed)
    fill_database(database, rng)
    agent_cls = ctl.NNQLearning if rl.algorithm == "q_learning" else ctl.NNSarsa
    agent = agent_cls(qnet, database, ctl.AgentConfig(alpha=rl.alpha, gamma=rl.gamma,
                                                      epsilon=rl.epsilon), rng)
    return agent, rng


def run_learning_benchmark(task: Path = DEFAULT_TASK, overrides: list[str] = (), repeats: int = 300,
                           iteration_ms: float | None = None, loop_iterations: int = 200,
                           torch_threads: int = 1) -> LearningReport:
    """Time update + training `repeats` times. Without `iteration_ms`, the full iteration is
    measured by a short loop benchmark (`loop_iterations`) in this process."""
    prepare_process(torch_threads)
    from vsrl.control.database import Sample

    cfg = load_task(task, list(overrides) + ['run.rerun="off"'])
    agent, rng = make_agent(cfg)
    db = agent.database
    ncols, nrows = db.grid_shape

    def update():
        s = (int(rng.integers(ncols)), int(rng.integers(nrows)))
        db.add(Sample(s, int(rng.integers(db.n_actions)), 30.0, s, int(rng.integers(db.n_actions))))

    update_s = time_calls(update, repeats)
    train_s = time_calls(agent.train, repeats)

    # Reference: the fit alone, torch SGD vs numpy SGD, same weights, inputs and targets.
    sgd_agent, _ = make_agent(cfg, optimizer="sgd")
    x, y = sgd_agent.regression_targets()
    y_net = y / sgd_agent.qnet.config.q_scale
    epochs = sgd_agent.qnet.config.epochs
    ref = NumpyQNet.from_torch(sgd_agent.qnet.model, sgd_agent.qnet.config.lr)
    torch_s = time_calls(lambda: sgd_agent.qnet.fit(x, y), repeats)
    numpy_s = time_calls(lambda: ref.fit(x, y_net, epochs), repeats)

    source = "given"
    if iteration_ms is None:
        from .loop import run_loop_benchmark

        loop = run_loop_benchmark(task, overrides, iterations=loop_iterations, rerun="save",
                                  bare_repeats=20, torch_threads=torch_threads)
        iteration_ms = loop.stages_ms["full iteration"]
        source = f"measured, {loop.iterations} it"
    return LearningReport(update_ms=1e3 * float(np.median(update_s)),
                          train_ms=1e3 * float(np.median(train_s)),
                          torch_sgd_fit_ms=1e3 * float(np.median(torch_s)),
                          numpy_sgd_fit_ms=1e3 * float(np.median(numpy_s)),
                          iteration_ms=float(iteration_ms), iteration_source=source,
                          samples=len(db), epochs=epochs, optimizer=agent.qnet.config.optimizer)
