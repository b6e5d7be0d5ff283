"""Per-iteration history of one servoing episode, stored column-wise in growable numpy buffers."""

from __future__ import annotations

import csv
import re
from pathlib import Path

import numpy as np

_INITIAL_CAPACITY = 256


class Trajectory:
    """One row per control iteration.

    Columns (after `arrays()`, T = number of rows, N = n_points, J = n_joints):
      iteration (T,) int, 1-based control iteration
      t (T,) float [s], simulated time
      camera_xyz_o (T, 3) [m], camera_rpy_deg_o (T, 3) [deg]: camera pose in the paper's frame o,
        R = Rz(yaw) Ry(pitch) Rx(roll)
      twist (T, 6) [vx, vy, vz [m/s], wx, wy, wz [rad/s]] commanded camera twist, optical frame
      q, qd (T, J) [rad, rad/s] joint positions and velocities (J may be 0 for the free camera)
      uv (T, N, 2) [px] measured features (u column, v row), NaN when invisible
      visible (T, N) bool
      error_norm (T,) [px] Euclidean norm of e = s - s*
      step (T,) int: hybrid controller step (1, 2; 0 if not hybrid)
      delta (T,) int: 1 while NN-RL is active (paper Fig. 9b), else 0
      state (T, 2): RL state (col, row) scaled to [0, 1], NaN if none
      action (T,) int, -1 if none; reward (T,) float, NaN if none
      controller (T,) str: which controller produced the twist ("nnrl", "ibvs", ...)
    """

    def __init__(self, n_points: int, n_joints: int):
        if n_points < 0 or n_joints < 0:
            raise ValueError("n_points and n_joints must be >= 0")
        self.n_points = int(n_points)
        self.n_joints = int(n_joints)
        n, j = self.n_points, self.n_joints
        # name -> (per-row shape, dtype); the order is the CSV column order.
        self._spec: dict[str, tuple[tuple[int, ...], type]] = {
            "iteration": ((), np.int64),
            "t": ((), np.float64),
            "camera_xyz_o": ((3,), np.float64),
            "camera_rpy_deg_o": ((3,), np.float64),
            "twist": ((6,), np.float64),
            "q": ((j,), np.float64),
            "qd": ((j,), np.float64),
            "uv": ((n, 2), np.float64),
            "visible": ((n,), np.bool_),
            "error_norm": ((), np.float64),
            "step": ((), np.int64),
            "delta": ((), np.int64),
            "state": ((2,), np.float64),
            "action": ((), np.int64),
            "reward": ((), np.float64),
        }
        self._len = 0
        self._buf = {k: np.empty((_INITIAL_CAPACITY, *s), dtype=d) for k, (s, d) in self._spec.items()}
        self._controller: list[str] = []

    def __len__(self) -> int:
        return self._len

    def append(
        self,
        *,
        iteration: int,
        t: float,
        camera_xyz_o,
        camera_rpy_deg_o,
        twist,
        q,
        qd,
        uv,
        visible,
        error_norm: float,
        step: int,
        delta: int,
        state=None,
        action: int = -1,
        reward: float = float("nan"),
        controller: str = "",
    ) -> None:
        """Add one iteration; shapes as in the class docstring (one row). Raises ValueError."""
        row = (
            ("iteration", iteration),
            ("t", t),
            ("camera_xyz_o", camera_xyz_o),
            ("camera_rpy_deg_o", camera_rpy_deg_o),
            ("twist", twist),
            ("q", q),
            ("qd", qd),
            ("uv", uv),
            ("visible", visible),
            ("error_norm", error_norm),
            ("step", step),
            ("delta", delta),
            ("state", (np.nan, np.nan) if state is None else state),
            ("action", -1 if action is None else action),
            ("reward", np.nan if reward is None else reward),
        )
        spec = self._spec
        # Every value is checked before any is written, so a bad row leaves no partial row.
        for name, value in row:
            if isinstance(value, np.ndarray):
                shape = value.shape
            elif isinstance(value, (int, float)):  # bool and numpy floats included
                shape = ()
            else:
                shape = np.shape(value)
            if shape != spec[name][0]:
                raise ValueError(f"Trajectory.append: {name} has shape {shape}, expected {spec[name][0]}")
        if self._len == len(self._buf["t"]):
            self._grow()
        i = self._len
        buf = self._buf
        for name, value in row:
            buf[name][i] = value
        self._controller.append(str(controller))
        self._len += 1

    def _grow(self) -> None:
        # Doubling keeps append amortised O(1) without knowing the episode length up front.
        for name, buf in self._buf.items():
            bigger = np.empty((2 * len(buf), *buf.shape[1:]), dtype=buf.dtype)
            bigger[: len(buf)] = buf
            self._buf[name] = bigger

    def arrays(self) -> dict[str, np.ndarray]:
        """Copies of all columns, stacked over rows (see the class docstring for shapes)."""
        out = {name: buf[: self._len].copy() for name, buf in self._buf.items()}
        out["controller"] = np.array(self._controller, dtype=str)
        return out

    # ----- CSV ---------------------------------------------------------------------------------

    def csv_header(self) -> list[str]:
        """Flat column names, one per scalar, in file order."""
        h = ["iteration", "t", "x", "y", "z", "roll", "pitch", "yaw", "vx", "vy", "vz", "wx", "wy", "wz"]
        h += [f"q{k}" for k in range(self.n_joints)]
        h += [f"qd{k}" for k in range(self.n_joints)]
        for k in range(self.n_points):
            h += [f"u{k}", f"v{k}"]
        h += [f"vis{k}" for k in range(self.n_points)]
        h += ["error_norm", "step", "delta", "state_col", "state_row", "action", "reward", "controller"]
        return h

    def write_csv(self, path: str | Path) -> Path:
        """Write all rows to `path` (floats with repr precision, so read_csv restores them exactly)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        a = self.arrays()
        n = self._len
        float_block = np.hstack(
            [
                a["t"].reshape(n, 1),
                a["camera_xyz_o"],
                a["camera_rpy_deg_o"],
                a["twist"],
                a["q"].reshape(n, -1),
                a["qd"].reshape(n, -1),
                a["uv"].reshape(n, -1),
            ]
        ).tolist()
        with path.open("w", newline="") as f:
            w = csv.writer(f)
            w.writerow(self.csv_header())
            for i in range(n):
                w.writerow(
                    [int(a["iteration"][i])]
                    + [repr(x) for x in float_block[i]]
                    + [int(x) for x in a["visible"][i]]
                    + [repr(float(a["error_norm"][i])), int(a["step"][i]), int(a["delta"][i])]
                    + [repr(float(x)) for x in a["state"][i]]
                    + [int(a["action"][i]), repr(float(a["reward"][i])), self._controller[i]]
                )
        return path


def read_csv(path: str | Path) -> Trajectory:
    """Rebuild a Trajectory from a file written by `Trajectory.write_csv`."""
    with Path(path).open(newline="") as f:
        reader = csv.reader(f)
        header = next(reader)
        rows = list(reader)
    n_points = sum(1 for h in header if re.fullmatch(r"u\d+", h))
    n_joints = sum(1 for h in header if re.fullmatch(r"q\d+", h))
    traj = Trajectory(n_points, n_joints)
    if traj.csv_header() != header:
        raise ValueError(f"{path}: header does not match a Trajectory({n_points}, {n_joints}) file")
    col = {h: k for k, h in enumerate(header)}

    def floats(row, names):
        return np.array([float(row[col[h]]) for h in names])

    q_names = [f"q{k}" for k in range(n_joints)]
    qd_names = [f"qd{k}" for k in range(n_joints)]
    uv_names = [c for k in range(n_points) for c in (f"u{k}", f"v{k}")]
    vis_names = [f"vis{k}" for k in range(n_points)]
    for row in rows:
        traj.append(
            iteration=int(row[col["iteration"]]),
            t=float(row[col["t"]]),
            camera_xyz_o=floats(row, ["x", "y", "z"]),
            camera_rpy_deg_o=floats(row, ["roll", "pitch", "yaw"]),
            twist=floats(row, ["vx", "vy", "vz", "wx", "wy", "wz"]),
            q=floats(row, q_names),
            qd=floats(row, qd_names),
            uv=floats(row, uv_names).reshape(n_points, 2),
            visible=np.array([row[col[h]] == "1" for h in vis_names], dtype=bool),
            error_norm=float(row[col["error_norm"]]),
            step=int(row[col["step"]]),
            delta=int(row[col["delta"]]),
            state=floats(row, ["state_col", "state_row"]),
            action=int(row[col["action"]]),
            reward=float(row[col["reward"]]),
            controller=row[col["controller"]],
        )
    return traj
