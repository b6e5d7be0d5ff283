"""summary.png: success rate and median iterations per controller, against each sweep axis
(seeds pooled), so a sweep's outcome reads at a glance next to summary.md's tables; and the
bar helpers the controller bench's figure shares.

Zero is drawn as zero: a group whose episodes all failed gets an "x" on the axis (a bar of
height 0 would be invisible, and a blank reads as "not run"); a median over fewer than `FEW`
successes (and fewer than the group has episodes) is drawn faded and hatched with its count
k/n above it, so that one success out of twenty does not look like a full result.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # headless: sweeps run on CI and cluster nodes
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import to_rgba  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402

from .results import group_key, group_stats  # noqa: E402
from .spec import POOLED_AXES  # noqa: E402

#: A median over fewer successes than this (unless that is every episode of its group) is
#: drawn faded and hatched, with its count.
FEW = 5
NO_SUCCESS = "x"  # the marker of a group without any success


def rate_bars(ax, x, successes, totals, width, color, label=None):
    """Success rate [%] bars at ``x``; a group with episodes and no success gets the
    `NO_SUCCESS` marker at 0; a group without episodes draws nothing."""
    x, k, n = np.asarray(x, float), np.asarray(successes, float), np.asarray(totals, float)
    rate = np.where(n > 0, 100.0 * k / np.maximum(n, 1), np.nan)
    ax.bar(x, rate, width, color=color, label=label)
    zero = (n > 0) & (k == 0)
    if zero.any():
        ax.plot(x[zero], np.zeros(int(zero.sum())), NO_SUCCESS, color=color, ms=6, mew=1.8,
                clip_on=False, zorder=4)


def median_bars(ax, x, median, successes, totals, width, color, *, spread=None, label=None,
                few: int = FEW):
    """Median iterations of the successes at ``x`` (``spread``: (2, K) lower / upper error
    bars, e.g. the IQR). No success: the `NO_SUCCESS` marker at 0. Fewer than ``few``
    successes out of more episodes: a faded, hatched bar with ``k/n`` above it."""
    x, med = np.asarray(x, float), np.asarray(median, float)
    k, n = np.asarray(successes, int), np.asarray(totals, int)
    solid = (k > 0) & (k >= np.minimum(few, n))
    weak = (k > 0) & ~solid
    yerr = None if spread is None else np.nan_to_num(np.asarray(spread, float))[:, solid]
    ax.bar(x[solid], med[solid], width, yerr=yerr, capsize=2 if yerr is not None else 0,
           color=color, label=label, error_kw={"lw": 0.8})
    if weak.any():
        ax.bar(x[weak], med[weak], width, facecolor=to_rgba(color, 0.25), edgecolor=color,
               hatch="////", lw=0.6)
        for xi, m, ki, ni in zip(x[weak], med[weak], k[weak], n[weak]):
            ax.annotate(f"{ki}/{ni}", (xi, m), xytext=(0, 2), textcoords="offset points",
                        ha="center", va="bottom", rotation=90, fontsize=6, color="0.15")
    none = (n > 0) & (k == 0)
    if none.any():
        ax.plot(x[none], np.zeros(int(none.sum())), NO_SUCCESS, color=color, ms=6, mew=1.8,
                clip_on=False, zorder=4)


def headroom(ax, fraction: float = 0.2) -> None:
    """y from 0 to the drawn data's top plus ``fraction`` of it: room for the k/n labels."""
    top = ax.dataLim.y1
    ax.set_ylim(0, top * (1 + fraction) if np.isfinite(top) and top > 0 else 1)


def key_handles(few: int = FEW) -> list:
    """Legend entries explaining the two symbols."""
    return [Line2D([], [], ls="", marker=NO_SUCCESS, color="0.2", ms=6, mew=1.8,
                   label="no success (0 %)"),
            Patch(facecolor="white", edgecolor="0.2", hatch="////",
                  label=f"median over < {few} successes (k/n above)")]


def summary_figure(records: list[dict], axes: list[str], path: Path, title: str = "",
                   level_order: dict[str, list[str]] | None = None,
                   split: str | None = None) -> Path | None:
    """Grouped bars, one column of panels per axis other than controller / seed: top, success
    rate [%] per controller and level; bottom, median iterations of the converged episodes.
    With `split` (an axis), one such pair of rows per level of it, and no column for it.
    level_order: axis -> labels in the sweep file's order (default: sorted).
    Returns the path, or None when there is nothing to draw."""
    order = level_order or {}
    others = [a for a in axes if a not in POOLED_AXES and a != split]
    if not records or not others:
        return None
    parts = [("", records)]
    if split is not None:
        parts = [(f"{split} = {lv}", [r for r in records if group_key(r, split) == lv])
                 for lv in _levels(records, split, order)]
    controllers = sorted({group_key(r, "controller") for r in records})
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    # A column wide enough for its bars: ten levels of three controllers need more than two.
    widths = [max(3.6, 0.3 * len(_levels(records, a, order)) * len(controllers) + 1.0) for a in others]
    fig, panels = plt.subplots(2 * len(parts), len(others), squeeze=False,
                               figsize=(sum(widths), 6.4 if split is None else 4.7 * len(parts)),
                               gridspec_kw={"width_ratios": widths})
    width = 0.8 / len(controllers)
    for p, (prefix, subset) in enumerate(parts):
        top, bottom = panels[2 * p], panels[2 * p + 1]
        for col, axis in enumerate(others):
            levels = _levels(subset, axis, order)
            x = np.arange(len(levels))
            for i, ctrl in enumerate(controllers):
                stats = [group_stats([r for r in subset if group_key(r, "controller") == ctrl
                                      and group_key(r, axis) == lv]) for lv in levels]
                n = [s["points"] for s in stats]  # an episode that raised counts as a failure
                k = [s["converged"] for s in stats]
                offset = (i - (len(controllers) - 1) / 2) * width
                c = colors[i % len(colors)]
                rate_bars(top[col], x + offset, k, n, width, c, label=ctrl)
                median_bars(bottom[col], x + offset, [s["iter_median"] for s in stats], k, n, width, c)
            for ax, ylabel in ((top[col], "success [%]"),
                               (bottom[col], "iterations to converge\n(median of the successes)")):
                ax.set_xticks(x, levels, rotation=30 if len(levels) > 4 else 0,
                              ha="right" if len(levels) > 4 else "center", fontsize=8)
                ax.set_xlabel(axis)
                ax.set_xlim(-0.5, len(levels) - 0.5)  # the same groups in both rows, aligned
                ax.grid(axis="y", alpha=0.3)
                ax.set_ylabel(ylabel, fontsize=9)
            top[col].set_ylim(0, 105)
            headroom(bottom[col])
            if prefix:
                top[col].set_title(prefix, fontsize=9, loc="left")
    handles, labels = panels[0, 0].get_legend_handles_labels()
    keys = key_handles()
    inch = 1.0 / fig.get_figheight()  # one inch in figure coordinates: the header's height
    fig.suptitle(title or f"{len(records)} episodes, seeds pooled", fontsize=10, x=0.01, ha="left",
                 y=1 - 0.08 * inch, va="top")
    fig.legend(handles + keys, labels + [h.get_label() for h in keys], loc="upper left",
               bbox_to_anchor=(0.01, 1 - 0.32 * inch), ncol=len(controllers) + 2, fontsize=8)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout(rect=(0, 0, 1, 1 - 0.6 * inch))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _levels(records: list[dict], axis: str, order: dict[str, list[str]]) -> list[str]:
    """The axis' levels present in `records`, in the sweep file's order, then any others sorted."""
    present = {group_key(r, axis) for r in records}
    known = order.get(axis) or sorted(present)
    return [lv for lv in known if lv in present] + sorted(present - set(known))
