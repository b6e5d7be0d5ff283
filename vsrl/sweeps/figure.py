"""summary.png: success rate and median iterations per controller, against each sweep axis
(seeds pooled), so a sweep's outcome reads at a glance next to summary.md's tables."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # headless: sweeps run on CI and cluster nodes
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .results import group_key, group_stats  # noqa: E402

_POOLED = ("controller", "run.seed", "draw")


def summary_figure(records: list[dict], axes: list[str], path: Path, title: str = "",
                   level_order: dict[str, list[str]] | None = None) -> Path | None:
    """Grouped bars, one column of panels per axis other than controller / seed: top, success
    rate [%] per controller and level; bottom, median iterations of the converged episodes.
    level_order: axis -> labels in the sweep file's order (default: sorted).
    Returns the path, or None when there is nothing to draw."""
    others = [a for a in axes if a not in _POOLED]
    if not records or not others:
        return None
    controllers = sorted({group_key(r, "controller") for r in records})
    fig, panels = plt.subplots(2, len(others), figsize=(3.6 * len(others), 6.0), squeeze=False)
    width = 0.8 / len(controllers)
    for col, axis in enumerate(others):
        present = {group_key(r, axis) for r in records}
        order = (level_order or {}).get(axis) or sorted(present)
        levels = [lv for lv in order if lv in present] + sorted(present - set(order))
        x = np.arange(len(levels))
        for i, ctrl in enumerate(controllers):
            stats = [group_stats([r for r in records if group_key(r, "controller") == ctrl
                                  and group_key(r, axis) == lv]) for lv in levels]
            success = [100 * s["success"] if s["points"] else np.nan for s in stats]
            iters = [s["iter_median"] for s in stats]
            offset = (i - (len(controllers) - 1) / 2) * width
            panels[0, col].bar(x + offset, success, width, label=ctrl)
            panels[1, col].bar(x + offset, iters, width, label=ctrl)
        for row, ylabel in ((0, "success [%]"), (1, "median iterations (converged)")):
            ax = panels[row, col]
            ax.set_xticks(x, levels)
            ax.set_xlabel(axis)
            ax.grid(axis="y", alpha=0.3)
            if col == 0:
                ax.set_ylabel(ylabel)
        panels[0, col].set_ylim(0, 105)
    handles, labels = panels[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="upper right", ncol=len(controllers), fontsize=8)
    fig.suptitle(title or f"{len(records)} episodes, seeds pooled", fontsize=10, x=0.3)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout(rect=(0, 0, 1, 0.95))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
