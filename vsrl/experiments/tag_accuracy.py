"""How far the AprilTag target's detected corners are from the ideal projection.

``python -m vsrl.experiments.tag_accuracy [--draws 40] [--out docs/bench/tag_accuracy.md]``

The poses and cameras of ``vsrl.experiments.centroid_accuracy`` (the free camera of
tasks/6_1_1_ideal_qlearning.toml, rendered features, no noise, the controller knowing the
lens; the desired pose, Table 1's start, ``--draws`` poses around Table 1's start and
``--draws`` near the desired pose, every corner at least 30 px inside the image), on the
"apriltag" target (tag36h11 id 0, its 0.2 m outer square on the four points): each corner the
detector finds (``vsrl.vision.tag``), undistorted with the true lens when there is one, against
the pinhole projection of the corner (Eq 6). Two refinements are compared: OpenCV's
cornerSubPix alone (``CORNER_REFINE_SUBPIX``) and that followed by the intersection of the
sides fitted to their sub-pixel edge points (``refine_by_edges``, the default). A lighting row repeats the poses around Table 1's start
under a lighting state drawn per pose from the ``[lighting]`` randomization range
(``LightingRandomization()``'s defaults). "found" counts the poses whose tag was detected; the
"inward" column is the mean error component towards the image of the tag's centre.
Results: docs/bench/tag_accuracy.md, summarised in docs/tag.md.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from vsrl.experiments.centroid_accuracy import BASE, CAMERAS, TASK, _inward, draw_poses
from vsrl.vision.exact import points_in_camera

TAG = ['scene.target="apriltag"']
REFINEMENTS = {"cornerSubPix": False, "cornerSubPix + fitted sides": True}


def _measure_set(env, oMcs, edge_refine: bool, lights=None):
    """(found, total, errors (K, 2), ideals (K, 2) per tag) over the poses ``oMcs``."""
    from vsrl.sim import poses as posefn
    from vsrl.sim.lighting import LightingState

    env.features.tag.edge_refine = edge_refine
    errs, found = [], 0
    for i, oMc in enumerate(oMcs):
        env.lighting.apply(lights[i] if lights is not None else LightingState())
        env.task.set_start_pose(*posefn.xyz_rpy_from_pose(oMc))
        ts = env.dm_env.reset()
        pose = ts.observation["camera_pose"]
        image = env._through_lens(ts.observation["image"])
        env.features.seed(pose)
        uv, visible, _, _ = env.features.measure(image, pose, noisy=False)
        if not visible.all():
            continue
        found += 1
        ideal = env.intrinsics.project(points_in_camera(pose, env.features.points_o))
        errs.append((uv - ideal, ideal))
    env.lighting.apply(LightingState())
    return found, len(oMcs), errs


def _cells(found, total, errs) -> str:
    if not errs:
        return f"{found} / {total} | - | - |"
    e = np.concatenate([x for x, _ in errs])
    n = np.linalg.norm(e, axis=1)
    inward = np.concatenate([_inward(x, i) for x, i in errs])
    return f"{found} / {total} | {n.mean():.3f} / {n.max():.3f} | {inward.mean():+.3f} |"


def measure(draws: int = 40, seed: int = 0) -> list[str]:
    """Markdown table rows: camera, poses, refinement, found, error mean / max, inward."""
    from vsrl.servo.config import load_text
    from vsrl.servo.env import ServoEnv
    from vsrl.sim.lighting import LightingRandomization

    rows, pose_sets = [], None
    for name, overrides in CAMERAS.items():
        cfg = load_text(TASK.read_text(), str(TASK), BASE + TAG + overrides)
        env = ServoEnv(cfg, str(TASK))
        try:
            if pose_sets is None:
                pose_sets = draw_poses(env.features.points_o, env.intrinsics, draws, seed)
            for poses_name, oMcs in pose_sets.items():
                for ref_name, edge in REFINEMENTS.items():
                    rows.append(f"| {name} | {poses_name} | {ref_name} | "
                                + _cells(*_measure_set(env, oMcs, edge)))
            if not overrides:
                rng = np.random.default_rng(seed)
                around = next(k for k in pose_sets if k.endswith("(+-10 cm, +-10 deg)"))
                lights = [LightingRandomization().draw(rng) for _ in pose_sets[around]]
                rows.append(f"| {name}, random light | {around} | cornerSubPix + fitted sides | "
                            + _cells(*_measure_set(env, pose_sets[around], True, lights)))
        finally:
            env.close()
    return rows


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m vsrl.experiments.tag_accuracy",
                                description=__doc__.split("\n\n")[0])
    p.add_argument("--draws", type=int, default=40, help="poses drawn in each box")
    p.add_argument("--seed", type=int, default=0, help="seed of the draws")
    p.add_argument("--out", type=Path, help="also write the report as markdown here, with date, "
                   "commit, machine and command (docs/bench/tag_accuracy.md)")
    args = p.parse_args(sys.argv[1:] if argv is None else argv)
    from vsrl.util.provenance import git_commit, study_report

    commit = git_commit()
    header = ["| camera | poses | refinement | found | error mean / max [px] | inward |",
              "|---|---|---|---|---|---|"]
    report = "\n".join(header + measure(args.draws, args.seed))
    print(report)
    if args.out is not None:
        args.out.write_text(study_report(
            "AprilTag corners against the ideal projection", "vsrl.experiments.tag_accuracy",
            sys.argv[1:] if argv is None else argv, commit, __doc__, report))
    return 0


if __name__ == "__main__":
    sys.exit(main())
