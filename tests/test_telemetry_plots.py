"""Figures are written, are PNGs, and are not blank."""

from __future__ import annotations

import numpy as np

from test_telemetry_helpers import AREAS, DESIRED_UV, H, W, feature_uv
from vsrl.telemetry import Trajectory
from vsrl.telemetry.plots import make_figures

_PNG = b"\x89PNG\r\n\x1a\n"


def _traj(n: int = 120) -> Trajectory:
    traj = Trajectory(4, 6)
    for k in range(n):
        uv = feature_uv(k, n)
        visible = np.ones(4, bool)
        if k < 10:  # a point outside the image at the start, as in the paper's Table 2 case
            visible[3] = False
            uv[3] = np.nan
        traj.append(iteration=k + 1, t=0.04 * k, camera_xyz_o=[0.001 * k, 0.0, 1.0 - 0.002 * k],
                    camera_rpy_deg_o=[0.0, 0.1 * k, 0.0], twist=[0.01, 0, 0, 0.0, np.deg2rad(1.0), 0],
                    q=np.zeros(6), qd=np.zeros(6), uv=uv, visible=visible,
                    error_norm=float(np.linalg.norm(uv[visible] - DESIRED_UV[visible])) + 1e-3,
                    step=1 if k < 40 else 2, delta=int(k < 40 or k % 7 == 0), controller="hybrid")
    return traj


def _is_nonblank_png(path) -> bool:
    import matplotlib.image as mpimg

    if path.read_bytes()[:8] != _PNG:
        return False
    pixels = mpimg.imread(path)
    return path.stat().st_size > 5000 and float(pixels[..., :3].std()) > 0.01


def test_make_figures_writes_the_five_pngs(tmp_path):
    paths = make_figures(_traj(), tmp_path / "fig", image_size=(W, H), desired_uv=DESIRED_UV, areas_px=AREAS, dt=0.04)
    names = sorted(p.name for p in paths)
    assert names == sorted(["camera_pose.png", "camera_velocity.png", "image_trajectories.png",
                            "error_norm.png", "switching.png"])
    for p in paths:
        assert _is_nonblank_png(p), p


# -- what a reader of the figures needs: the task, one x axis, references, labels -------------

TASK = "6_3_hybrid_demo"
DESIRED_XYZ, DESIRED_RPY = (0.8, -0.6, 0.0), (0.0, 0.0, 0.0)


def _figures(dt: float = 1.0, tolerance_px: float = 30.0, traj: Trajectory | None = None):
    from vsrl.telemetry.plots import run_figures

    return run_figures(traj or _traj(60), image_size=(W, H), desired_uv=DESIRED_UV, areas_px=AREAS,
                       dt=dt, task=TASK, desired_xyz_o=DESIRED_XYZ, desired_rpy_deg_o=DESIRED_RPY,
                       tolerance_px=tolerance_px)


def _close(figs):
    import matplotlib.pyplot as plt

    for fig in figs.values():
        plt.close(fig)


def _main_axes(fig):
    """The figure's plotting axes (secondary axes are their children, not in fig.axes)."""
    return [ax for ax in fig.axes if ax.get_label() != "<colorbar>"]


def test_run_figures_use_the_headless_backend():
    import matplotlib

    figs = _figures()
    _close(figs)
    assert matplotlib.get_backend().lower() == "agg"


def test_every_run_figure_names_the_task_and_labels_its_axes():
    figs = _figures()
    try:
        for name, fig in figs.items():
            axes = _main_axes(fig)
            assert TASK in axes[0].get_title(), name
            for ax in axes:
                assert ax.get_ylabel().strip(), (name, "y")
            # shared x axes are labelled once, on the bottom panel
            assert axes[-1].get_xlabel().strip(), (name, "x")
            if name != "image_trajectories.png":
                assert axes[-1].get_xlabel().startswith("iteration"), name
        assert "[px]" in _main_axes(figs["image_trajectories.png"])[0].get_xlabel()
    finally:
        _close(figs)


def _top_time_axes(fig):
    return [child for ax in fig.axes for child in ax.child_axes]


def test_time_is_a_second_axis_only_where_an_iteration_is_not_one_second():
    paper, realtime = _figures(dt=1.0), _figures(dt=0.04)
    try:
        for name in ("camera_pose.png", "camera_velocity.png", "error_norm.png", "switching.png"):
            assert not _top_time_axes(paper[name]), name
            assert "1 s" in _main_axes(paper[name])[-1].get_xlabel(), name
            (sec,) = _top_time_axes(realtime[name])
            assert "time [s]" in sec.get_xlabel() and "0.04" in sec.get_xlabel(), name
            # iteration 26 is t = 25 dt = 1 s on the episode's clock
            forward, _ = sec._functions
            assert np.isclose(forward(np.array([26.0]))[0], 1.0)
    finally:
        _close(paper)
        _close(realtime)


def _horizontal_levels(ax) -> list[float]:
    out = []
    for line in ax.get_lines():
        y = np.asarray(line.get_ydata(), float)
        if len(y) == 2 and y[0] == y[1] and np.allclose(line.get_xdata(), [0, 1]):
            out.append(float(y[0]))
    return out


def test_camera_pose_draws_the_desired_pose_dashed():
    figs = _figures()
    try:
        pos, rpy = _main_axes(figs["camera_pose.png"])
        assert sorted(_horizontal_levels(pos)) == sorted(DESIRED_XYZ)
        assert sorted(_horizontal_levels(rpy)) == sorted(DESIRED_RPY)
        assert "desired" in [t.get_text() for t in pos.get_legend().get_texts()]
    finally:
        _close(figs)


def test_error_norm_draws_the_tolerance_and_the_hybrid_switch():
    figs = _figures(tolerance_px=12.5)
    try:
        (ax,) = _main_axes(figs["error_norm.png"])
        assert 12.5 in _horizontal_levels(ax)
        lo, hi = ax.get_ylim()
        assert lo <= 12.5 <= hi  # the line is inside the plot, not clipped away
        # _traj switches to step 2 at iteration 41: a vertical marker there
        verticals = [line.get_xdata()[0] for line in ax.get_lines()
                     if len(line.get_xdata()) == 2 and np.allclose(line.get_ydata(), [0, 1])]
        assert verticals == [41]
    finally:
        _close(figs)


def test_image_plane_shows_the_desired_features():
    figs = _figures()
    try:
        (ax,) = _main_axes(figs["image_trajectories.png"])
        stars = [line for line in ax.get_lines() if line.get_label() == "desired"]
        assert len(stars) == 1 and np.allclose(stars[0].get_xydata(), DESIRED_UV)
    finally:
        _close(figs)


def test_a_run_passes_its_task_pose_and_tolerance_to_the_figures(monkeypatch, tmp_path):
    import vsrl.telemetry.plots as plots
    from vsrl import run as runner

    seen = {}
    monkeypatch.setattr(plots, "make_figures", lambda traj, out, **kw: seen.update(kw) or [])
    runner.main(["tasks/6_3_ibvs.toml", "--out", str(tmp_path / "out"), "--rerun", "off",
                 "--max-iterations", "3", "--quiet", "--set", 'scene.plant="free"',
                 "--set", 'features.source="exact"'])
    assert seen["task"] == "6_3_ibvs" and seen["tolerance_px"] == 30.0
    assert tuple(seen["desired_xyz_o"]) == (0.8, -0.6, 0.0) and seen["dt"] == 1.0
