"""Static PNG figures in the style of the paper's Sections 6-7 (matplotlib, headless).

A run's figures/ (`make_figures`): camera_pose (position [m], roll/pitch/yaw [deg], the desired
pose dashed), camera_velocity (linear [m/s], angular [deg/s]), image_trajectories (u, v [px],
the desired features as stars, the hybrid's areas), error_norm ([px], log axis, the stop
tolerance dashed and the hybrid's step 1 -> 2 iteration dotted; the hybrid switches on the
tracked point's cell, not on an error level, so there is no switch threshold to draw) and
switching (delta and the hybrid step). Every title starts with the task's name; every time
plot is over the iteration, with the time [s] on a second axis on top where an iteration is
not 1 s (scene.control_dt, e.g. 0.04 s in the *_realtime tasks).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # runs on CI and over ssh: never try to open a display
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

from .areas import normalize_areas  # noqa: E402
from .trajectory import Trajectory  # noqa: E402

_DPI = 120
_XYZ = ("x", "y", "z")


def run_figures(
    traj: Trajectory,
    *,
    image_size: tuple[int, int],
    desired_uv,
    areas_px=None,
    dt: float | None = None,
    task: str = "",
    desired_xyz_o=None,
    desired_rpy_deg_o=None,
    tolerance_px: float | None = None,
) -> dict:
    """The run's figures, file name -> open Figure (the caller saves and closes them).

    Every time plot has one x axis, the iteration; where the clock is not 1 s per iteration
    (scene.control_dt = ``dt`` [s], else read from the trajectory's ``t`` column) a second axis
    on top gives the time [s]. image_size (w, h) [px]; desired_uv (N, 2) [px]; areas_px: see
    `areas.normalize_areas` (e.g. [("area 1", (u_min, v_min, u_max, v_max)), ...]); task: the
    task's name, in every title; desired_xyz_o (3,) [m] / desired_rpy_deg_o (3,) [deg]: the
    desired camera pose, drawn dashed on camera_pose; tolerance_px: controller.tolerance_px,
    drawn on error_norm.
    """
    a = traj.arrays()
    clock = _seconds_per_iteration(a["t"], a["iteration"], dt)
    desired = (None if desired_xyz_o is None else np.asarray(desired_xyz_o, float).reshape(3),
               None if desired_rpy_deg_o is None else np.asarray(desired_rpy_deg_o, float).reshape(3))
    return {
        "camera_pose.png": _camera_pose(a, clock, task, desired),
        "camera_velocity.png": _camera_velocity(a, clock, task),
        "image_trajectories.png": _image_trajectories(a, image_size, desired_uv, areas_px, task),
        "error_norm.png": _error_norm(a, clock, task, tolerance_px),
        "switching.png": _switching(a, clock, task),
    }


def make_figures(traj: Trajectory, out_dir: str | Path, **kwargs) -> list[Path]:
    """Write camera_pose, camera_velocity, image_trajectories, error_norm and switching PNGs
    into ``out_dir``; the keywords are `run_figures`'. Returns the written paths."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    return [_save(fig, out_dir / name) for name, fig in run_figures(traj, **kwargs).items()]


def make_band_figure(bands: dict, paper_points: dict | None, out_path: str | Path, *,
                     title: str, levels: dict | None = None,
                     seconds_per_iteration: float = 1.0) -> Path:
    """Error norm vs iteration over seeds: a median line and an interquartile band per
    controller, with the paper's Table 3 values as markers in the controller's colour.

    bands: name -> (iterations (L,), q25 (L,), median (L,), q75 (L,)) [px], NaN where unknown;
    paper_points: name -> (iterations (K,), values (K,)) [px] or None; levels: label -> value
    [px] drawn as horizontal reference lines (e.g. the stop tolerance); seconds_per_iteration:
    the tasks' clock (scene.control_dt [s]), for the time axis (`iteration_axis`).
    """
    fig, ax = plt.subplots(figsize=(7.5, 4.8))
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    color_of = {name: colors[k % len(colors)] for k, name in enumerate(bands)}
    positive = True
    for name, (it, q25, q50, q75) in bands.items():
        c = color_of[name]
        ax.fill_between(it, q25, q75, color=c, alpha=0.3, lw=0, label=f"{name} IQR")
        ax.plot(it, q50, color=c, lw=1.0, label=f"{name} median")
        finite = np.asarray(q25)[np.isfinite(q25)]
        positive &= bool(len(finite) == 0 or finite.min() > 0)
    for name, (it, vals) in (paper_points or {}).items():
        c = color_of.get(name, colors[(len(color_of)) % len(colors)])
        # White-filled and on top: the markers stay visible over the noisy median lines.
        ax.plot(it, vals, "o", mfc="white", mec=c, mew=1.8, ms=7, zorder=5, label=f"{name} (paper)")
    for label, value in (levels or {}).items():
        ax.axhline(value, color="0.4", ls=":", lw=1)
        # at the left: the curves start far above the levels, and the paper's last markers
        # sit at the right end
        ax.annotate(label, (0.01, value), xycoords=("axes fraction", "data"), ha="left",
                    va="bottom", fontsize=8, color="0.3")
    if positive:
        ax.set_yscale("log")  # 400 px down to ~28 px: the approach and the noise floor both show
        ax.yaxis.set_major_formatter(matplotlib.ticker.ScalarFormatter())
        ax.yaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        ax.set_yticks([30, 60, 100, 200, 400])
    iteration_axis(ax, seconds_per_iteration)
    ax.set_ylabel("feature error norm [px]")
    ax.set_title(title)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8, ncol=2)
    return _save(fig, Path(out_path))


def _save(fig, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=_DPI)
    plt.close(fig)  # figures are not garbage collected while pyplot holds them
    return path


def titled(what: str, task: str = "") -> str:
    """A figure title that names the task: ``"TASK: what"`` (``what`` alone without a task)."""
    return f"{task}: {what}" if task else what


def _seconds_per_iteration(t, iteration, dt: float | None) -> float:
    """The clock [s per iteration]: ``dt`` when given, else the slope of the trajectory's
    ``t`` column over its iterations, else 1 s (the paper's clock)."""
    if dt is not None and np.isfinite(dt) and dt > 0:
        return float(dt)
    t, iteration = np.asarray(t, float), np.asarray(iteration, float)
    ok = np.isfinite(t)
    if ok.sum() >= 2:
        di, dtt = np.diff(iteration[ok]), np.diff(t[ok])
        slope = dtt[di > 0] / di[di > 0]
        if len(slope) and np.median(slope) > 0:
            return float(np.median(slope))
    return 1.0


def iteration_axis(ax, seconds_per_iteration: float, *, top: bool = True) -> None:
    """Label ``ax``'s x axis "iteration"; where an iteration is not 1 s, add (``top``) a second
    x axis on top with the time [s] of the same iterations (t = (iteration - 1) dt, the
    episode's clock), or say the clock in the label of an axis that cannot carry one."""
    dt = float(seconds_per_iteration)
    if abs(dt - 1.0) < 1e-9:
        ax.set_xlabel("iteration (1 s each)")
        return
    ax.set_xlabel("iteration")
    if top:
        sec = ax.secondary_xaxis("top", functions=(lambda i: (i - 1.0) * dt, lambda s: s / dt + 1.0))
        sec.set_xlabel(f"time [s] ({dt:g} s per iteration)", fontsize=9)
        sec.tick_params(labelsize=8)


def _legend_outside(ax, **kw) -> None:
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, borderaxespad=0.0, **kw)


def _two_panels(a, clock, top, bottom, ylabels, title, references=(None, None)):
    """Two stacked plots over the iteration; top/bottom: [(label, series), ...];
    references: per panel None or a value per series, drawn dashed in the series' colour."""
    fig, axes = plt.subplots(2, 1, sharex=True, figsize=(8, 5.8))
    it = a["iteration"]
    for ax, series, ylabel, ref in zip(axes, (top, bottom), ylabels, references):
        lines = [ax.plot(it, values, label=name)[0] for name, values in series]
        if ref is not None:
            for line, value in zip(lines, ref):
                ax.axhline(value, color=line.get_color(), ls="--", lw=1.0, alpha=0.9)
            ax.plot([], [], color="0.3", ls="--", lw=1.0, label="desired")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
        _legend_outside(ax)
    iteration_axis(axes[0], clock)
    axes[0].set_xlabel("")  # the shared axis is labelled once, below
    iteration_axis(axes[1], clock, top=False)
    axes[0].set_title(title)
    return fig


def _camera_pose(a, clock, task, desired):
    return _two_panels(
        a, clock, [(n, a["camera_xyz_o"][:, k]) for k, n in enumerate(_XYZ)],
        [(n, a["camera_rpy_deg_o"][:, k]) for k, n in enumerate(("roll", "pitch", "yaw"))],
        ("position [m]", "orientation [deg]"), titled("camera pose in frame o", task), desired)


def _camera_velocity(a, clock, task):
    return _two_panels(
        a, clock, [(n, a["twist"][:, k]) for k, n in enumerate(("vx", "vy", "vz"))],
        [(n, np.rad2deg(a["twist"][:, 3 + k])) for k, n in enumerate(("wx", "wy", "wz"))],
        ("linear velocity [m/s]", "angular velocity [deg/s]"),
        titled("camera twist (optical frame)", task))


def _image_trajectories(a, image_size, desired_uv, areas_px, task):
    w, h = image_size
    uv = a["uv"]
    desired_uv = np.asarray(desired_uv, dtype=float).reshape(-1, 2)
    fig, ax = plt.subplots(figsize=(8.5, 0.85 * 6.5 * h / w + 1.2))
    ax.add_patch(Rectangle((0, 0), w, h, fill=False, ec="black", lw=1.2))
    area_colors = ("tab:green", "tab:orange", "tab:purple", "tab:brown")
    for k, area in enumerate(normalize_areas(areas_px)):
        ax.add_patch(Rectangle((area.u_min, area.v_min), area.width, area.height, fill=False,
                               ec=area_colors[k % len(area_colors)], lw=1.2, ls="--", label=area.label))
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for p in range(uv.shape[1] if uv.ndim == 3 else 0):
        c = colors[p % len(colors)]
        ax.plot(uv[:, p, 0], uv[:, p, 1], color=c, lw=1.0, label=f"P{p + 1}")  # NaN rows leave gaps
        seen = np.flatnonzero(np.isfinite(uv[:, p, 0]))
        if len(seen):
            ax.plot(*uv[seen[0], p], "o", color=c, mfc="none", ms=8)
            ax.plot(*uv[seen[-1], p], "s", color=c, ms=4)
    if len(desired_uv):
        ax.plot(desired_uv[:, 0], desired_uv[:, 1], "k*", ms=10, zorder=5, label="desired")
    ax.plot([], [], "ko", mfc="none", label="start")
    ax.plot([], [], "ks", ms=4, label="final")
    margin = 0.05 * max(w, h)
    ax.set_xlim(-margin, w + margin)
    ax.set_ylim(h + margin, -margin)  # image convention: v grows downward
    ax.set_aspect("equal")
    ax.set_xlabel("u [px]")
    ax.set_ylabel("v [px]")
    ax.set_title(titled("feature trajectories in the image plane", task))
    _legend_outside(ax)
    ax.grid(alpha=0.2)
    return fig


def plain_log_labels(axis) -> None:
    """Log-axis tick labels as plain numbers (30, 100, 400 rather than 3 x 10^1), minor ones
    only where the axis spans few decades (matplotlib's thinning)."""
    axis.set_major_formatter(matplotlib.ticker.FuncFormatter(lambda v, _: f"{v:g}"))
    axis.set_minor_formatter(matplotlib.ticker.LogFormatter(labelOnlyBase=False,
                                                            minor_thresholds=(1.5, 0.6)))


def step_switch_iteration(a) -> int | None:
    """The first iteration of the hybrid's step 2 after a step-1 one (Fig 3: the tracked point
    reached area 1), or None when the run never switched (IBVS, PBVS and policies report step 2
    throughout)."""
    step = np.asarray(a["step"])
    idx = np.flatnonzero((step[1:] == 2) & (step[:-1] == 1))
    return int(a["iteration"][idx[0] + 1]) if len(idx) else None


def _error_norm(a, clock, task, tolerance_px):
    fig, ax = plt.subplots(figsize=(8.5, 4.4))
    err = a["error_norm"]
    ax.plot(a["iteration"], err, label="error norm")
    finite = err[np.isfinite(err)]
    if len(finite) and finite.min() > 0:
        ax.set_yscale("log")  # convergence is exponential under IBVS: a line on a log axis
        plain_log_labels(ax.yaxis)
    if tolerance_px is not None:
        ax.axhline(tolerance_px, color="tab:red", ls="--", lw=1.2,
                   label=f"tolerance {tolerance_px:g} px\n(controller.tolerance_px)")
    switch = step_switch_iteration(a)
    if switch is not None:
        # The hybrid switches on the tracked point's cell (area 1), not on an error level.
        ax.axvline(switch, color="0.35", ls=":", lw=1.2, label=f"hybrid step 1 -> 2\n(iteration {switch})")
    iteration_axis(ax, clock)
    ax.set_ylabel("feature error norm [px]")
    ax.set_title(titled("feature error norm", task))
    ax.grid(alpha=0.3, which="both")
    _legend_outside(ax)
    return fig


def _switching(a, clock, task):
    fig, (ax_d, ax_s) = plt.subplots(2, 1, sharex=True, figsize=(8, 4.8))
    ax_d.step(a["iteration"], a["delta"], where="post", color="tab:red")
    ax_d.set_ylabel("delta\n(1 = NN-RL, 0 = IBVS)")
    ax_d.set_ylim(-0.1, 1.1)
    ax_d.set_yticks([0, 1])
    ax_s.step(a["iteration"], a["step"], where="post", color="tab:blue")
    ax_s.set_ylabel("hybrid step (Fig 3)")
    ax_s.set_ylim(-0.1, 2.2)
    ax_s.set_yticks([0, 1, 2])
    iteration_axis(ax_d, clock)
    ax_d.set_xlabel("")
    iteration_axis(ax_s, clock, top=False)
    ax_d.set_title(titled("switching parameter and hybrid step", task))
    for ax in (ax_d, ax_s):
        ax.grid(alpha=0.3)
    return fig
