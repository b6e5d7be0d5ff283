"""Q-function approximator: 3 inputs -> 15 tanh -> 1 linear (Section 4.3, 6.1.1).

Inputs, all in [0, 1]: ``col / (ncols-1)``, ``row / (nrows-1)``,
``action / (n_actions-1)``. The raw network output is ``Q / q_scale``: Eq 18's
rewards (up to 100) and their discounted sums would otherwise need large output
weights that a small-initialised tanh net reaches only after many epochs. The scale
is part of the model, so ``q()`` and ``fit()`` speak plain Q units.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch

from . import _checks


@dataclass(frozen=True)
class QNetConfig:
    """Network and optimiser settings.

    Attributes:
        hidden: hidden tanh units (paper: 15).
        init_scale: initial weights and biases ~ U(-init_scale, init_scale)
            ("small random values", Section 4.3).
        q_scale: Q units per unit of network output (see module docstring).
        optimizer: "adam" or "sgd" (plain full-batch gradient descent).
        lr: learning rate of the optimiser. Adam at 0.03 with 3 epochs learnt the
            test grid world (tests/test_control_learning.py) about as well as 0.01
            with 5 epochs, for 40 % less compute.
        epochs: full-batch passes per ``fit`` call (one call per control iteration);
            3 passes on ~550 samples take ~1-3 ms with one torch thread.
    """

    hidden: int = 15
    init_scale: float = 0.1
    q_scale: float = 100.0
    optimizer: str = "adam"
    lr: float = 0.03
    epochs: int = 3

    def __post_init__(self) -> None:
        _checks.integer("hidden", self.hidden, 1)
        _checks.positive("init_scale", self.init_scale)
        _checks.positive("q_scale", self.q_scale)
        _checks.choice("optimizer", self.optimizer, ("adam", "sgd"))
        _checks.positive("lr", self.lr)
        _checks.integer("epochs", self.epochs, 1)


class QNetwork:
    """Q(s, a) for a ``grid_shape = (ncols, nrows)`` grid and ``n_actions`` actions.

    Args:
        grid_shape: (ncols, nrows), both >= 2.
        n_actions: >= 2.
        config: :class:`QNetConfig`.
        generator: seeded ``torch.Generator`` for the initial weights.
    Computation is in float64: the net is tiny, and hand-checked tests stay exact.
    """

    def __init__(self, grid_shape: tuple[int, int], n_actions: int, config: QNetConfig,
                 generator: torch.Generator):
        self.ncols = _checks.integer("grid_shape[0]", grid_shape[0], 2)
        self.nrows = _checks.integer("grid_shape[1]", grid_shape[1], 2)
        self.n_actions = _checks.integer("n_actions", n_actions, 2)
        self.config = config
        self.model = torch.nn.Sequential(
            torch.nn.Linear(3, config.hidden, dtype=torch.float64),
            torch.nn.Tanh(),
            torch.nn.Linear(config.hidden, 1, dtype=torch.float64),
        )
        with torch.no_grad():
            for p in self.model.parameters():
                p.uniform_(-config.init_scale, config.init_scale, generator=generator)
        self.optimizer = self._make_optimizer()

    def _make_optimizer(self) -> torch.optim.Optimizer:
        params = self.model.parameters()
        if self.config.optimizer == "adam":
            return torch.optim.Adam(params, lr=self.config.lr)
        return torch.optim.SGD(params, lr=self.config.lr)

    def inputs(self, cells: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """Scaled network inputs, shape (M, 3), from cells (M, 2) and action indices (M,)."""
        cells = np.asarray(cells, dtype=float).reshape(-1, 2)
        actions = np.asarray(actions, dtype=float).reshape(-1)
        return np.column_stack((cells[:, 0] / (self.ncols - 1), cells[:, 1] / (self.nrows - 1),
                                actions / (self.n_actions - 1)))

    def q(self, cells: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """Q(s, a), shape (M,), for cells (M, 2) and action indices (M,)."""
        x = torch.from_numpy(self.inputs(cells, actions))
        with torch.no_grad():
            return (self.model(x)[:, 0] * self.config.q_scale).numpy()

    def q_table(self, cells: np.ndarray) -> np.ndarray:
        """Q(s, a) for every action, shape (M, n_actions), for cells (M, 2)."""
        cells = np.asarray(cells, dtype=float).reshape(-1, 2)
        m = cells.shape[0]
        acts = np.tile(np.arange(self.n_actions), m)
        return self.q(np.repeat(cells, self.n_actions, axis=0), acts).reshape(m, self.n_actions)

    def q_values(self, cell: tuple[int, int]) -> np.ndarray:
        """Q(cell, a) for a = 0..n_actions-1, shape (n_actions,)."""
        return self.q_table(np.asarray(cell, dtype=float)[None, :])[0]

    def fit(self, inputs: np.ndarray, targets: np.ndarray, epochs: int | None = None,
            lr: float | None = None) -> float:
        """Full-batch backprop of the squared error to ``targets`` (M,) [Q units].

        Args:
            inputs: scaled inputs (M, 3), see :meth:`inputs`.
            epochs, lr: override the config for this call.
        Returns the mean squared error [Q units^2] before the last step.
        """
        x = torch.as_tensor(np.asarray(inputs, dtype=float).reshape(-1, 3))
        y = torch.as_tensor(np.asarray(targets, dtype=float).reshape(-1)) / self.config.q_scale
        if x.shape[0] != y.shape[0]:
            raise ValueError(f"inputs has {x.shape[0]} rows, targets {y.shape[0]}")
        if x.shape[0] == 0:
            return float("nan")
        if lr is not None:
            for group in self.optimizer.param_groups:
                group["lr"] = _checks.positive("lr", lr)
        loss = torch.zeros(())
        for _ in range(self.config.epochs if epochs is None else _checks.integer("epochs", epochs, 1)):
            self.optimizer.zero_grad()
            loss = torch.mean((self.model(x)[:, 0] - y) ** 2)
            loss.backward()
            self.optimizer.step()
        if lr is not None:
            for group in self.optimizer.param_groups:
                group["lr"] = self.config.lr
        return float(loss.detach()) * self.config.q_scale**2

    def state_dict(self) -> dict:
        """Weights, optimiser state and the shape/config needed to rebuild the net."""
        return {"model": self.model.state_dict(), "optimizer": self.optimizer.state_dict(),
                "grid_shape": (self.ncols, self.nrows), "n_actions": self.n_actions,
                "config": asdict(self.config)}

    def load_state_dict(self, state: dict) -> None:
        if tuple(state["grid_shape"]) != (self.ncols, self.nrows) or state["n_actions"] != self.n_actions:
            raise ValueError(f"state is for grid {state['grid_shape']} x {state['n_actions']} actions, "
                             f"this net is {(self.ncols, self.nrows)} x {self.n_actions}")
        self.model.load_state_dict(state["model"])
        self.optimizer.load_state_dict(state["optimizer"])

    def save(self, path) -> None:
        torch.save(self.state_dict(), path)

    @classmethod
    def load(cls, path) -> "QNetwork":
        state = torch.load(path, weights_only=True)
        net = cls(state["grid_shape"], state["n_actions"], QNetConfig(**state["config"]), torch.Generator())
        net.load_state_dict(state)
        return net
