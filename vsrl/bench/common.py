"""Shared set-up of the benchmarks: environment, threads, the task, a full database."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vsrl.util.provenance import REPO_ROOT, machine  # noqa: F401 - re-used by the benchmarks

DEFAULT_TASK = REPO_ROOT / "tasks" / "6_3_hybrid.toml"


def prepare_process(torch_threads: int = 1) -> None:
    """The renderer's environment (``vsrl.sim`` sets MUJOCO_GL in one place), and few torch
    threads: torch's pool fights llvmpipe's render threads on a small machine (one thread
    cut a full iteration from 12.5 to 8 ms)."""
    import torch

    import vsrl.sim  # noqa: F401

    torch.set_num_threads(int(torch_threads))


def load_task(path: Path, overrides: list[str]):
    from vsrl.servo.config import load_text

    return load_text(Path(path).read_text(), str(path), list(overrides))


def fill_database(db, rng: np.random.Generator, n: int | None = None) -> int:
    """Add random distinct transitions until `db` holds `n` samples (default: its capacity),
    so a training pass works on a full database; returns the number stored."""
    from vsrl.control.database import Sample

    target = db.capacity if n is None else min(n, db.capacity)
    ncols, nrows = db.grid_shape
    rewards = (100.0, 30.0, -30.0, 0.0)
    for _ in range(50 * target):  # bounded: merges of near-identical samples are rare
        if len(db) >= target:
            break
        s = (int(rng.integers(ncols)), int(rng.integers(nrows)))
        s_next = (min(ncols - 1, max(0, s[0] + int(rng.integers(-1, 2)))),
                  min(nrows - 1, max(0, s[1] + int(rng.integers(-1, 2)))))
        db.add(Sample(s, int(rng.integers(db.n_actions)), float(rng.choice(rewards)), s_next,
                      int(rng.integers(db.n_actions)), bool(rng.random() < 0.05)))
    return len(db)
