"""Q-function approximator: 3 inputs -> 15 tanh -> 1 linear (Section 4.3, 6.1.1).

Inputs, all in [0, 1]: ``col / (ncols-1)``, ``row / (nrows-1)``,
``action / (n_actions-1)``. The raw network output is ``Q / q_scale``: Eq 18's
rewards (up to 100) and their discounted sums would otherwise need large output
weights that a small-initialised tanh net reaches only after many epochs. The scale
is part of the model, so ``q()`` and ``fit()`` speak plain Q units.
"""

from __future__ import annotations

import copy
import math
from dataclasses import asdict, dataclass

import numpy as np
import torch

from vsrl import checks as _checks


@dataclass(frozen=True)
class QNetConfig:
    """Network and optimiser settings.

    Attributes:
        hidden: hidden tanh units (paper: 15).
        init_scale: initial weights and biases ~ U(-init_scale, init_scale)
            ("small random values", Section 4.3).
        q_scale: Q units per unit of network output (see module docstring).
        optimizer: "adam" or "sgd" (plain full-batch gradient descent).
        lr: learning rate of the optimiser (the tasks' 0.01 with Adam).
        epochs: full-batch passes per ``fit`` call (one call per control iteration);
            5 passes on ~550 samples take ~2-4 ms with one torch thread.
        max_loss: mean squared error [Q units^2] above which a ``fit`` call counts as an
            exploding loss and is skipped. Eq 18's rewards bound |Q| by 100 / (1 - gamma)
            (about 330 at gamma 0.7), so an honest error stays under ~1e6; the default 1e8
            (an rms error of 1e4) only trips on divergence or corrupt targets.
    """

    hidden: int = 15
    init_scale: float = 0.1
    q_scale: float = 100.0
    optimizer: str = "adam"
    lr: float = 0.01
    epochs: int = 5
    max_loss: float = 1e8

    def __post_init__(self) -> None:
        _checks.integer("hidden", self.hidden, 1)
        _checks.positive("init_scale", self.init_scale)
        _checks.positive("q_scale", self.q_scale)
        _checks.choice("optimizer", self.optimizer, ("adam", "sgd"))
        _checks.positive("lr", self.lr)
        _checks.integer("epochs", self.epochs, 1)
        _checks.positive("max_loss", self.max_loss)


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
        #: ``fit`` calls skipped because the loss, a gradient or a weight was not finite or
        #: the loss exceeded ``config.max_loss``; the weights stayed at the last good ones.
        self.skipped_updates = 0

    def _make_optimizer(self) -> torch.optim.Optimizer:
        params = self.model.parameters()
        # fused: one kernel for all four weight tensors instead of ~12 small ops per tensor,
        # which is most of Adam's cost on a 76-weight net (about 20 % of a fit call here).
        if self.config.optimizer == "adam":
            return torch.optim.Adam(params, lr=self.config.lr, fused=True)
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
            return (self._forward(x) * self.config.q_scale).numpy()

    def _forward(self, x: torch.Tensor) -> torch.Tensor:
        """Raw network output (M,) for scaled inputs x (M, 3): the same maths as ``self.model``,
        written as two fused matrix products to skip the per-module call overhead."""
        first, _, last = self.model
        hidden = torch.tanh(torch.addmm(first.bias, x, first.weight.t()))
        return torch.addmm(last.bias, hidden, last.weight.t())[:, 0]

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
        Returns the mean squared error [Q units^2] before the last step, or NaN when the
        update was skipped: a non-finite input or target, a non-finite or exploding
        (> ``config.max_loss``) loss, or a non-finite gradient or weight in any epoch
        restores the weights and optimiser state from before the call and counts one
        ``skipped_updates``. A corrupt sample therefore costs one iteration's learning,
        never the network.
        """
        x_np = np.asarray(inputs, dtype=float).reshape(-1, 3)
        y_np = np.asarray(targets, dtype=float).reshape(-1)
        if x_np.shape[0] != y_np.shape[0]:
            raise ValueError(f"inputs has {x_np.shape[0]} rows, targets {y_np.shape[0]}")
        if x_np.shape[0] == 0:
            return float("nan")
        n_epochs = self.config.epochs if epochs is None else _checks.integer("epochs", epochs, 1)
        if lr is not None:
            _checks.positive("lr", lr)
        if not (np.isfinite(x_np).all() and np.isfinite(y_np).all()):
            return self._skip(None)
        x = torch.from_numpy(x_np)
        y = torch.from_numpy(y_np / self.config.q_scale)
        # Roll-back point for a divergence in a later epoch (a few hundred floats).
        snapshot = self._snapshot()
        if lr is not None:
            for group in self.optimizer.param_groups:
                group["lr"] = lr
        try:
            loss_q = math.nan
            for _ in range(n_epochs):
                self.optimizer.zero_grad()
                loss = torch.nn.functional.mse_loss(self._forward(x), y)
                loss_q = loss.item() * self.config.q_scale**2
                if not math.isfinite(loss_q) or loss_q > self.config.max_loss:
                    return self._skip(snapshot)
                loss.backward()
                self.optimizer.step()
            # One check at the end instead of one per epoch: a non-finite gradient makes the
            # stepped weights non-finite, which this catches (and the next epoch's loss too).
            weights = torch.cat([p.detach().reshape(-1) for p in self.model.parameters()])
            if not bool(torch.isfinite(weights).all()):
                return self._skip(snapshot)
            return loss_q
        finally:
            if lr is not None:
                for group in self.optimizer.param_groups:
                    group["lr"] = self.config.lr

    def _snapshot(self) -> tuple[list, list]:
        """Copies of the weights and of the optimiser's per-weight state (Adam's moments and
        step count). Cloning the tensors directly is ~10x cheaper than deep-copying
        ``optimizer.state_dict()``, which matters at one fit per control iteration."""
        params = list(self.model.parameters())
        return ([p.detach().clone() for p in params],
                [{k: v.clone() if torch.is_tensor(v) else copy.copy(v)
                  for k, v in self.optimizer.state.get(p, {}).items()} for p in params])

    def _skip(self, snapshot: tuple[list, list] | None) -> float:
        """Count a skipped update and put back the weights from before it (if any stepped)."""
        self.skipped_updates += 1
        if snapshot is not None:
            with torch.no_grad():
                for p, w, st in zip(self.model.parameters(), *snapshot):
                    p.copy_(w)
                    p.grad = None
                    if st:
                        self.optimizer.state[p] = st
                    else:  # no state before this fit (first Adam step, plain SGD)
                        self.optimizer.state.pop(p, None)
        return math.nan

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
