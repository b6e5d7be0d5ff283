"""How far the rendered features are from the ideal projection, with and without a lens.

``python -m vsrl.experiments.centroid_accuracy [--draws 40] [--out docs/bench/centroid_accuracy.md]``

For each camera (no lens at fx = fy, no lens at fx != fy, the mild lens of docs/camera.md, a
strong lens) it builds the servo environment of tasks/6_1_1_ideal_qlearning.toml on the free
camera (rendered features, no noise, the controller knowing the lens) and measures the four
points at the same poses for every camera: the desired pose, Table 1's start, ``--draws`` poses
in a box around Table 1's start (+-10 cm, +-10 deg; discs ~17 px across) and ``--draws`` near
the desired pose (+-15 cm, +-15 deg; discs ~35 px across, spread out to the image's edges),
every point at least 30 px inside the image. Each measured point (the blob centroid,
undistorted with the true lens when there is one) is compared with the pinhole projection of
the disc's centre (Eq 6), and the error is split in two:

* geometry: the area centroid of the disc's exact image minus the projection of its centre.
  A disc is a black cylinder (radius 1.5 cm, 0.5 mm tall) standing on the plate: its image is
  the convex hull of its two rims' projections, so off the optical axis its side wall widens
  it on the side facing the image centre; seen at an angle it is not imaged symmetrically
  about its centre's image; and through a lens, the centroid of the distorted disc is not the
  distorted image of its centre (the hull's outline is sent through the lens, its centroid
  taken and undistorted back).
* pixels: the measured point minus that exact centroid: the render's pixel sampling (no
  multisampling), the threshold, the lens resampling (bilinear ``cv2.remap``).

The "inward" columns are the mean error component towards the image of the target's centre
(the mean of the four projections): positive = the measured point sits inside the square.
:func:`synthetic` isolates the distorted-blob effect on flat discs of a given pixel radius.
Results: docs/bench/centroid_accuracy.md, summarised in docs/camera.md.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from vsrl.vision.exact import points_in_camera
from vsrl.vision.lens import Distortion

REPO = Path(__file__).resolve().parents[2]
TASK = REPO / "tasks/6_1_1_ideal_qlearning.toml"
BASE = ['scene.plant="free"', 'controller.kind="ibvs"', 'features.source="pixels"',
        "disturbances.noise_sigma_px=0.0", 'run.rerun="off"', 'camera.controller_distortion="known"']
#: Table 1's start [m, deg] in frame o, and the box the other starts are drawn from.
TABLE1 = ((0.688, -0.7, -0.5), (5.0, -5.0, 5.0))
BOX = {"position_m": (0.1, 0.1, 0.1), "rpy_deg": (10.0, 10.0, 10.0)}
#: Around the desired pose (0.5 m from the target, discs ~35 px across) with the points spread
#: over the whole image, out to its edges, where a lens bends the most.
NEAR_DESIRED = {"position_m": (0.15, 0.15, 0.1), "rpy_deg": (15.0, 15.0, 15.0)}
MARGIN_PX = 30.0
#: name -> overrides of the camera.
CAMERAS = {
    "no lens, fx = fy = 579.4": [],
    "no lens, fx = 600, fy = 560": ["camera.fx=600.0", "camera.fy=560.0", "camera.cx=330.0",
                                    "camera.cy=230.0"],
    "mild lens (k1 = -0.12, k2 = 0.03, p1 = 0.001, p2 = -0.0008)":
        ["camera.distortion=[-0.12, 0.03, 0.001, -0.0008, 0.0]"],
    "strong lens (k1 = -0.25, k2 = 0.08)": ["camera.distortion=[-0.25, 0.08, 0.0, 0.0, 0.0]"],
}
RIM_SAMPLES = 720


@dataclass
class Row:
    camera: str
    poses: str
    points: int
    mean_px: float  # mean |measured - projection of the centre|
    max_px: float
    inward_px: float  # mean component towards the target's image centre
    geometry_mean_px: float  # mean |exact image centroid - projection of the centre|
    geometry_max_px: float
    geometry_inward_px: float
    pixels_mean_px: float  # mean |measured - exact image centroid|
    pixels_max_px: float
    pixels_inward_px: float


def _discs_o(env) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The target's discs in frame o: top-face centres (4, 3) (the feature points), plate axes
    (4, 2, 3), radii (4,) [m] and the height vector (4, 3) [m] from top face to bottom face."""
    from vsrl.sim import poses

    physics = env.physics
    oMw = poses.inverse(physics.paper_world_pose())
    model = physics.model
    names = sorted(model.geom(i).name for i in range(model.ngeom) if model.geom(i).name.startswith("disc_"))
    centres, axes, radii, heights = [], [], [], []
    for name in names:
        xpos = physics.named.data.geom_xpos[name]
        xmat = physics.named.data.geom_xmat[name].reshape(3, 3)
        radius, half = model.geom(name).size[:2]
        # The face the camera sees: the cylinder's top, half its height above its centre.
        centres.append(oMw[:3, :3] @ (xpos + half * xmat[:, 2]) + oMw[:3, 3])
        axes.append((oMw[:3, :3] @ xmat[:, :2]).T)
        radii.append(radius)
        heights.append(oMw[:3, :3] @ (-2.0 * half * xmat[:, 2]))
    return np.array(centres), np.array(axes), np.array(radii), np.array(heights)


def _polygon_centroid(p: np.ndarray) -> np.ndarray:
    x, y = p[:, 0], p[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cross = x * yn - xn * y
    area = cross.sum() / 2.0
    return np.array([((x + xn) * cross).sum(), ((y + yn) * cross).sum()]) / (6.0 * area)


def exact_centroids(oMc: np.ndarray, discs, K, lens: Distortion | None, side: bool = True) -> np.ndarray:
    """(4, 2) area centroids of the discs' exact images, undistorted back to ideal pixels.

    A disc is a black cylinder standing on the plate; its image is the convex hull of its two
    rims' projections (``side`` False: the top face alone), sent through the lens."""
    from scipy.spatial import ConvexHull

    centres, axes, radii, heights = discs
    t = np.linspace(0.0, 2.0 * np.pi, RIM_SAMPLES, endpoint=False)
    out = []
    for c, (a, b), r, h in zip(centres, axes, radii, heights):
        rim_o = c + r * (np.cos(t)[:, None] * a + np.sin(t)[:, None] * b)
        rim = K.project(points_in_camera(oMc, rim_o))
        if side:
            both = np.vstack((rim, K.project(points_in_camera(oMc, rim_o + h))))
            rim = both[ConvexHull(both).vertices]
        if lens is not None:
            rim = lens.distort_pixels(rim, K)
        centroid = _polygon_centroid(rim)[None]
        out.append(lens.undistort_pixels(centroid, K)[0] if lens is not None else centroid[0])
    return np.array(out)


def _inward(err: np.ndarray, ideal: np.ndarray) -> np.ndarray:
    towards = ideal.mean(axis=0) - ideal
    towards /= np.linalg.norm(towards, axis=1, keepdims=True)
    return (err * towards).sum(axis=1)


def draw_poses(points_o: np.ndarray, K, draws: int, seed: int) -> dict[str, list[np.ndarray]]:
    """The pose sets (oMc (4, 4) each): the desired pose, Table 1's start, and ``draws`` starts
    drawn in :data:`BOX` around it, each seeing every point :data:`MARGIN_PX` inside the image."""
    from vsrl.sim import poses
    from vsrl.sim.start_distribution import StartBox, draw_valid

    desired = poses.pose_from_xyz_rpy((0.8, -0.6, 0.0), (0.0, 0.0, 0.0))
    start = poses.pose_from_xyz_rpy(*TABLE1)
    rng = np.random.default_rng(seed)
    def box(around, half):
        return [draw_valid(StartBox(**half), rng, start_oMc=around, desired_oMc=desired,
                           points_o=points_o, intrinsics=K, margin_px=MARGIN_PX,
                           max_attempts=1000)[0] for _ in range(draws)]

    return {"desired pose (0.5 m, fronto-parallel)": [desired], "Table 1 start": [start],
            f"{draws} poses around Table 1's start (+-10 cm, +-10 deg)": box(start, BOX),
            f"{draws} poses near the desired one (+-15 cm, +-15 deg)": box(desired, NEAR_DESIRED)}


def measure(draws: int = 40, seed: int = 0) -> list[Row]:
    """One row per camera and pose set; every camera sees the same poses."""
    from vsrl.servo.config import load_text
    from vsrl.servo.env import ServoEnv
    from vsrl.sim import poses as posefn

    rows, pose_sets = [], None
    for name, overrides in CAMERAS.items():
        cfg = load_text(TASK.read_text(), str(TASK), BASE + overrides)
        env = ServoEnv(cfg, str(TASK))
        try:
            K, lens, discs, points_o = env.intrinsics, env.lens, _discs_o(env), env.features.points_o
            if pose_sets is None:
                pose_sets = draw_poses(points_o, K, draws, seed)
            for poses_name, oMcs in pose_sets.items():
                items = []
                for oMc in oMcs:
                    env.task.set_start_pose(*posefn.xyz_rpy_from_pose(oMc))
                    step = env.reset(seed=0)
                    if not step.features.visible.all():
                        continue
                    ideal = K.project(points_in_camera(step.camera_pose, points_o))
                    items.append((step.features.uv, ideal, exact_centroids(step.camera_pose, discs, K, lens)))
                rows.append(_row(name, poses_name, items))
        finally:
            env.close()
    return rows


def _row(camera: str, poses_name: str, items: list) -> Row:
    uv, ideal, exact = (np.concatenate([i[k] for i in items]) for k in range(3))
    n_total, n_geo, n_pix = (np.linalg.norm(e, axis=1) for e in (uv - ideal, exact - ideal, uv - exact))
    inward = np.concatenate([_inward(i[0] - i[1], i[1]) for i in items])
    geometry_inward = np.concatenate([_inward(i[2] - i[1], i[1]) for i in items])
    pixels_inward = np.concatenate([_inward(i[0] - i[2], i[1]) for i in items])
    return Row(camera, poses_name, len(uv), float(n_total.mean()), float(n_total.max()),
               float(inward.mean()), float(n_geo.mean()), float(n_geo.max()), float(geometry_inward.mean()),
               float(n_pix.mean()), float(n_pix.max()), float(pixels_inward.mean()))


def synthetic(lens: Distortion, blob_radius_px: float, radii_px=(100, 200, 300),
              K=None) -> list[tuple[float, float, float]]:
    """The distorted-blob effect alone, on flat discs of ``blob_radius_px`` [px] in the ideal
    image centred ``radii_px`` [px] from the principal point (16 directions, discs inside the
    image): (radius, mean, max) of |undistort(centroid(distorted disc)) - centre| [px]."""
    from vsrl.vision.camera import Intrinsics

    K = Intrinsics.from_fovy(45.0, 640, 480) if K is None else K
    t = np.linspace(0.0, 2.0 * np.pi, RIM_SAMPLES, endpoint=False)
    circle = blob_radius_px * np.column_stack((np.cos(t), np.sin(t)))
    out = []
    for radius in radii_px:
        errs = []
        for angle in np.linspace(0.0, 2.0 * np.pi, 16, endpoint=False):
            c = np.array([K.u0 + radius * np.cos(angle), K.v0 + radius * np.sin(angle)])
            if not (blob_radius_px <= c[0] <= K.width - 1 - blob_radius_px
                    and blob_radius_px <= c[1] <= K.height - 1 - blob_radius_px):
                continue
            centroid = _polygon_centroid(lens.distort_pixels(c + circle, K))
            errs.append(float(np.linalg.norm(lens.undistort_pixels(centroid[None], K)[0] - c)))
        out.append((float(radius), float(np.mean(errs)), float(np.max(errs))))
    return out


def synthetic_table() -> str:
    lenses = {name: Distortion(*[float(x) for x in o[0].split("=")[1].strip("[]").split(",")])
              for name, o in CAMERAS.items() if o and o[0].startswith("camera.distortion")}
    lines = ["| lens | blob radius [px] | 100 px from the centre | 200 px | 300 px |", "|---|---|---|---|---|"]
    for name, lens in lenses.items():
        for blob in (8.0, 14.0, 28.0):
            cells = " | ".join(f"{m:.3f} / {x:.3f}" for _, m, x in synthetic(lens, blob))
            lines.append(f"| {name.split(' (')[0]} | {blob:g} | {cells} |")
    return "\n".join(lines)


def table(rows: list[Row]) -> str:
    lines = [("| camera | poses | points | error mean / max [px] | inward | geometry mean / max | inward "
              "| pixels mean / max | inward |"), "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r.camera} | {r.poses} | {r.points} | {r.mean_px:.3f} / {r.max_px:.3f} | "
                     f"{r.inward_px:+.3f} | {r.geometry_mean_px:.3f} / {r.geometry_max_px:.3f} | "
                     f"{r.geometry_inward_px:+.3f} | {r.pixels_mean_px:.3f} / {r.pixels_max_px:.3f} | "
                     f"{r.pixels_inward_px:+.3f} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m vsrl.experiments.centroid_accuracy",
                                description=__doc__.split("\n\n")[0])
    p.add_argument("--draws", type=int, default=40, help="starts drawn around Table 1's")
    p.add_argument("--seed", type=int, default=0, help="seed of the first draw")
    p.add_argument("--json", type=Path, help="also write the rows as JSON here")
    p.add_argument("--out", type=Path, help="also write the report as markdown here, with date, "
                   "commit, machine and command (docs/bench/centroid_accuracy.md)")
    args = p.parse_args(sys.argv[1:] if argv is None else argv)
    from vsrl.util.provenance import git_commit, study_report

    commit = git_commit()  # before anything is written
    rows = measure(args.draws, args.seed)
    report = "\n\n".join([
        table(rows), ("Distorted-blob effect alone: flat discs of the given radius in the ideal image, "
                      "|undistort(area centroid of the distorted disc) - centre|, mean / max over 16 "
                      "directions [px] (`synthetic`):"), synthetic_table()])
    print(report)
    if args.json is not None:
        args.json.write_text(json.dumps([asdict(r) for r in rows], indent=1))
    if args.out is not None:
        args.out.write_text(study_report(
            "Rendered centroids against the ideal projection", "vsrl.experiments.centroid_accuracy",
            sys.argv[1:] if argv is None else argv, commit, __doc__, report))
    return 0


if __name__ == "__main__":
    sys.exit(main())
