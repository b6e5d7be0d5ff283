"""Reference only: a hand-written numpy 3-15-1 tanh network with full-batch plain SGD on the
mean squared error, the same maths as `vsrl.control.qnet.QNetwork` with optimizer "sgd".

Used by `python -m vsrl.bench learning` to put torch's per-call overhead in proportion; the
controllers always use the torch network.
"""

from __future__ import annotations

import numpy as np


class NumpyQNet:
    """W1 (15, 3), b1 (15,), W2 (1, 15), b2 (1,), float64; outputs in network units."""

    def __init__(self, W1, b1, W2, b2, lr: float):
        self.W1, self.b1 = np.array(W1, dtype=float), np.array(b1, dtype=float)
        self.W2, self.b2 = np.array(W2, dtype=float), np.array(b2, dtype=float)
        self.lr = float(lr)

    @classmethod
    def from_torch(cls, model, lr: float) -> "NumpyQNet":
        """Copy the weights of a torch Sequential(Linear, Tanh, Linear)."""
        l1, l2 = model[0], model[2]
        return cls(l1.weight.detach().numpy(), l1.bias.detach().numpy(),
                   l2.weight.detach().numpy(), l2.bias.detach().numpy(), lr)

    def forward(self, x: np.ndarray) -> np.ndarray:
        """x (M, 3) -> (M,)."""
        return (np.tanh(x @ self.W1.T + self.b1) @ self.W2.T)[:, 0] + self.b2[0]

    def sgd_step(self, x: np.ndarray, y: np.ndarray) -> float:
        """One forward/backward pass of mean((f(x) - y)^2) and a plain SGD step; returns the
        loss before the step."""
        h = np.tanh(x @ self.W1.T + self.b1)  # (M, 15)
        out = (h @ self.W2.T)[:, 0] + self.b2[0]
        err = out - y
        m = x.shape[0]
        d_out = (2.0 / m) * err  # dL/d out, (M,)
        gW2 = d_out @ h  # (15,)
        gb2 = d_out.sum()
        d_h = np.outer(d_out, self.W2[0]) * (1.0 - h * h)  # (M, 15)
        gW1 = d_h.T @ x  # (15, 3)
        gb1 = d_h.sum(axis=0)
        self.W2[0] -= self.lr * gW2
        self.b2[0] -= self.lr * gb2
        self.W1 -= self.lr * gW1
        self.b1 -= self.lr * gb1
        return float(np.mean(err * err))

    def fit(self, x: np.ndarray, y: np.ndarray, epochs: int) -> float:
        loss = float("nan")
        for _ in range(epochs):
            loss = self.sgd_step(x, y)
        return loss
