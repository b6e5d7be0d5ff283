"""Start distributions drawn for many members at once: ``vsrl.sim.start_distribution``'s
redraw rule (``draw_valid``) on stacked arrays.

Each member keeps its own generator and draws the same numbers, in the same order, as the single
environment's ``draw_valid`` on that generator: one attempt of either shape consumes
``DRAWS_PER_ATTEMPT`` unit doubles (``rng.random(6)``: one call per member and attempt, a few
microseconds, where the single draw and its visibility test cost ~0.4 ms). The poses come from
the same geometry as the single draw (the shapes' ``poses`` method, on M rows), and
the visibility test (every point, or ``min_visible`` of them, in front of the
camera and inside the image shrunk by ``margin_px``) are computed for all members together.
Members that fail draw again; after ``max_attempts`` a StartError, as ``draw_valid``.

Poses are (R (M, 3, 3), p (M, 3)) of oMc in the paper's world frame o; angles as the single draws.
"""

from __future__ import annotations

import numpy as np

from vsrl.vision.batch_camera import exact_features

from .start_distribution import DRAWS_PER_ATTEMPT, StartBox, StartError, StartShell


def draw_valid(distribution, rngs: list, *, start_oMc: np.ndarray, desired_oMc: np.ndarray,
               points_o: np.ndarray, intrinsics, margin_px: float = 0.0, max_attempts: int = 100,
               min_visible: int | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``start_distribution.draw_valid`` for len(rngs) members, member i drawing from rngs[i]:
    (R (M, 3, 3), p (M, 3), attempts (M,)). StartError if a member finds no valid start in
    ``max_attempts`` draws (its generator has then consumed them, as the single one's)."""
    points_o = np.asarray(points_o, float)
    M = len(rngs)
    need = len(points_o) if min_visible is None else min(int(min_visible), len(points_o))
    center = points_o.mean(axis=0)
    if isinstance(distribution, StartBox):
        from .poses import xyz_rpy_from_pose

        xyz, rpy = xyz_rpy_from_pose(start_oMc)

        def draw(u):
            return distribution.poses(u, xyz, rpy)
    elif isinstance(distribution, StartShell):
        def draw(u):
            return distribution.poses(u, desired_oMc, center)
    else:
        raise TypeError(f"not a start distribution: {distribution!r}")
    R = np.empty((M, 3, 3))
    p = np.empty((M, 3))
    attempts = np.zeros(M, dtype=np.int64)
    todo = np.arange(M)
    while len(todo):
        if attempts[todo[0]] >= max_attempts:
            raise StartError(f"no start of {distribution!r} in {max_attempts} draws sees "
                             f"{'every target point' if need == len(points_o) else f'{need} of the target points'}")
        u = np.array([rngs[m].random(DRAWS_PER_ATTEMPT) for m in todo.tolist()])
        Rt, pt = draw(u)
        attempts[todo] += 1
        _, visible, _ = exact_features(Rt, pt, points_o, intrinsics, margin_px)
        ok = visible.sum(axis=1) >= need
        R[todo[ok]], p[todo[ok]] = Rt[ok], pt[ok]
        todo = todo[~ok]
    return R, p, attempts
