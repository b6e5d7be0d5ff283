"""IBVS (Eq 5) for N observations at once: pure functions on stacked arrays.

The batched form of ``vsrl.control.ibvs.IBVS.compute``, for free-camera sweeps, benches and
batched environments that servo many cameras as one batch. Per member, with the same settings
(``IBVSConfig``), the same controller intrinsics and the same goal (s*, Z*):

* usable points: visible, and (unless ``interaction = "desired"``) with a depth in (0, inf);
* ``e = s - s*`` (Eq 1) and the pixel interaction matrix ``L`` (Eq 12, corrected as in
  ``vsrl.vision.interaction``: rows ``fu [-1/Z, 0, x/Z, xy, -(1+x^2), y]`` and
  ``fv [0, -1/Z, y/Z, 1+y^2, -xy, -x]``) on the usable points only;
* gain ``lambda`` (constant, or ``AdaptiveGain`` of ``|e|`` or, with ``adaptive.norm = "visp"``,
  of ``||L^+ e||_inf``), twist ``-(lambda/dt) L^+ e``
  (Eq 5), then ``saturate`` (one common factor so ``|v| <= max_linear``, ``|w| <= max_angular``);
* no command (zero twist, ``valid`` False) with fewer than ``min_points`` usable points or a
  rank-deficient ``L``.

A member's unusable points enter as zero rows of ``e`` and ``L``: a zero row changes neither the
singular values of ``L`` nor ``L^+ e``, so every member keeps the stacked shape (N, 2n, 6).

``L^+ e``: two solvers.

* ``"normal"`` (default): for ``L`` of full column rank, ``L^+ e = (L^T L)^-1 L^T e``, solved by a
  Cholesky factorisation of the 6 x 6 ``L^T L`` written out over the batch (a few hundred numpy
  operations on (N,) columns: ~1.4 us per member at N = 1024, against ~16 us for N LAPACK SVDs). ``L`` counts as rank-deficient
  when a Cholesky pivot falls below ``1e-13`` times the largest diagonal entry of ``L^T L``
  (condition numbers of ``L`` beyond ~3e6), where the single controller's SVD would still return a
  (huge, then saturated) twist up to ~5e14. Squaring the condition number costs digits; one step
  of refinement on the residual ``e - L x`` wins them back (tests/test_vector_env.py compares
  60-iteration trajectories with the single controller's to 1e-9).
* ``"svd"``: ``np.linalg.svd`` on the stacked matrices, numpy's rank rule and pseudo-inverse cutoff
  as ``IBVS.compute`` (``vsrl.util.small_linalg``): the single controller's numbers near
  singular configurations too, at ~16 us per member.

Shapes: N members, n points. Pixels [px], depths [m], twists [m/s, rad/s] in the optical frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vsrl.vision.camera import Intrinsics

from .ibvs import IBVSConfig, adaptive_gain_law, gain_argument

SOLVERS = ("normal", "svd")
#: Relative Cholesky pivot below which L^T L counts as singular (solver "normal").
PIVOT_TOL = 1e-13
_EPS = float(np.finfo(float).eps)


@dataclass(frozen=True)
class BatchControl:
    """The batched ``ControlOutput``: twist (N, 6) [m/s, rad/s] (zero where not valid), valid
    (N,) bool, and the ``IBVSInfo`` diagnostics as (N,) arrays: error_norm [px] over the used
    points, gain lam, n_points used, saturation factor (1: unsaturated)."""

    twist: np.ndarray
    valid: np.ndarray
    error_norm: np.ndarray
    lam: np.ndarray
    n_points: np.ndarray
    saturation: np.ndarray


def saturate(twist: np.ndarray, max_linear: float, max_angular: float) -> tuple[np.ndarray, np.ndarray]:
    """``vsrl.control.ibvs.saturate`` per row: twists (N, 6) scaled by one factor each so that
    ``|v| <= max_linear`` [m/s] and ``|w| <= max_angular`` [rad/s]; (twists, factors (N,))."""
    v, w = twist[:, :3], twist[:, 3:]
    lin = np.sqrt(np.einsum("ij,ij->i", v, v))
    ang = np.sqrt(np.einsum("ij,ij->i", w, w))
    with np.errstate(divide="ignore", invalid="ignore"):
        factor = np.minimum(np.where(lin > max_linear, max_linear / lin, 1.0),
                            np.where(ang > max_angular, max_angular / ang, 1.0))
    return twist * factor[:, None], factor


def gain(config: IBVSConfig, error: np.ndarray, velocity: np.ndarray | None = None) -> np.ndarray:
    """``IBVSConfig.gain`` per member: lam, or the adaptive gain (``adaptive_gain_law``) of
    ``gain_argument``: the pixel error norm of ``error`` (N, 2n) [px] (norm "pixels"), or
    ``||L^+ e||_inf`` of ``velocity`` (N, n_dof) (norm "visp"). (N,) gains."""
    a = config.adaptive
    if a is None:
        return np.full(len(error), float(config.lam))
    return adaptive_gain_law(gain_argument(a.norm, error, velocity), a.lam_0, a.lam_inf, a.slope)


def pixel_interaction_matrices(uv: np.ndarray, Z: np.ndarray, intrinsics: Intrinsics) -> np.ndarray:
    """Eq 12 (corrected) in pixels for N x n points: uv (N, n, 2) [px], Z (N, n) [m] ->
    (N, 2n, 6), rows point after point (x row then y row), as
    ``vsrl.vision.interaction.pixel_interaction_matrix`` per member (NaN where uv or Z is)."""
    K = intrinsics
    x = (uv[..., 0] - K.u0) / K.fu
    y = (uv[..., 1] - K.v0) / K.fv
    iz = 1.0 / Z
    zero = np.zeros_like(x)
    row_x = np.stack((-iz, zero, x * iz, x * y, -(1.0 + x * x), y), axis=-1) * K.fu
    row_y = np.stack((zero, -iz, y * iz, 1.0 + y * y, -(x * y), -x), axis=-1) * K.fv
    return np.stack((row_x, row_y), axis=2).reshape(uv.shape[0], -1, 6)


def _cholesky(A: np.ndarray) -> tuple[list, np.ndarray]:
    """``A = G G^T`` for N symmetric positive semi-definite k x k matrices (N, k, k), over the
    batch: (G, ok (N,) bool), G lower triangular as a list of rows of (N,) columns (one
    contiguous array per entry: the k(k+1)/2 entries cost one vector operation each, where
    strided (N, k, k) slices cost several). A member whose pivot falls below ``PIVOT_TOL`` x its
    largest diagonal entry is not ok (its G is meaningless, but finite)."""
    k = A.shape[1]
    a = [[np.ascontiguousarray(A[:, i, j]) for j in range(i + 1)] for i in range(k)]
    scale = a[0][0]
    for i in range(1, k):
        scale = np.maximum(scale, a[i][i])
    tol = PIVOT_TOL * scale
    ok = np.ones(len(A), dtype=bool)
    G: list = [[None] * (i + 1) for i in range(k)]
    for j in range(k):
        d = a[j][j]
        for m in range(j):
            d = d - G[j][m] * G[j][m]
        bad = ~(d > tol)
        ok &= ~bad
        gjj = np.sqrt(np.where(bad, 1.0, d))
        G[j][j] = gjj
        inv = 1.0 / gjj
        for i in range(j + 1, k):
            x = a[i][j]
            for m in range(j):
                x = x - G[i][m] * G[j][m]
            G[i][j] = x * inv
    return G, ok


def _cholesky_solve(G: list, b: list) -> list:
    """x with ``G G^T x = b`` for the factor of :func:`_cholesky` and b a list of k (N,)
    columns: forward then back substitution, one vector operation per entry."""
    k = len(b)
    y = [None] * k
    for j in range(k):  # G y = b
        v = b[j]
        for m in range(j):
            v = v - G[j][m] * y[m]
        y[j] = v / G[j][j]
    x = [None] * k
    for j in range(k - 1, -1, -1):  # G^T x = y
        v = y[j]
        for m in range(j + 1, k):
            v = v - G[m][j] * x[m]
        x[j] = v / G[j][j]
    return x


def _normal_solve(L: np.ndarray, e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``L^+ e`` for full-column-rank L (N, m, k), e (N, m): the normal equations
    ``L^T L x = L^T e`` by Cholesky, then one step of refinement on the residual
    (``x += (L^T L)^-1 L^T (e - L x)``, the "corrected semi-normal equations"), which wins
    back most of the digits squaring the condition number lost. (x (N, k), ok (N,))."""
    Lt = L.transpose(0, 2, 1)
    G, ok = _cholesky(Lt @ L)
    k = L.shape[2]

    def solve(rhs: np.ndarray) -> np.ndarray:  # rhs (N, m) -> (L^T L)^-1 L^T rhs, (N, k)
        b = (Lt @ rhs[:, :, None])[:, :, 0]
        return np.stack(_cholesky_solve(G, [b[:, j] for j in range(k)]), axis=1)

    x = solve(e)
    r = e - (L @ x[:, :, None])[:, :, 0]
    return x + solve(r), ok


def _svd_solve(L: np.ndarray, e: np.ndarray, n_rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``L^+ e`` by numpy's SVD, with ``IBVS.compute``'s rank rule (tolerance
    ``s_max max(rows, cols) eps`` on the member's own row count) and ``np.linalg.pinv``'s cutoff."""
    u, s, vt = np.linalg.svd(L, full_matrices=False)
    tol = s[:, 0] * np.maximum(n_rows, L.shape[2]) * _EPS
    ok = np.sum(s > tol[:, None], axis=1) >= L.shape[2]
    s_inv = 1.0 / np.where(s > 1e-15 * s[:, :1], s, np.inf)
    x = np.einsum("nji,nj,nkj,nk->ni", vt, s_inv, u, e)
    return x, ok


def ibvs(uv: np.ndarray, visible: np.ndarray, depth: np.ndarray, uv_desired: np.ndarray,
         Z_desired: np.ndarray, intrinsics: Intrinsics, config: IBVSConfig,
         solver: str = "normal") -> BatchControl:
    """Eq 5 for N observations (module docstring).

    Args:
        uv: (N, n, 2) measured pixels s [px] (NaN rows where not visible).
        visible: (N, n) bool.
        depth: (N, n) estimated depths Z_hat [m] (the "current" and "mean" modes).
        uv_desired: (n, 2) s* [px]; Z_desired: (n,) Z* [m].
        intrinsics: the camera model the controller believes.
        config: the [ibvs] settings (gain, dt, interaction mode, bounds, translation_only,
            min_points).
        solver: "normal" or "svd" (module docstring).
    """
    if solver not in SOLVERS:
        raise ValueError(f"solver must be one of {SOLVERS}, got {solver!r}")
    uv = np.asarray(uv, dtype=float)
    N, n = visible.shape
    mode = config.interaction
    if mode == "desired":
        usable = np.asarray(visible, dtype=bool)
    else:
        usable = visible & (depth > 0.0) & (depth < math.inf)
    n_use = usable.sum(axis=1)
    e = np.where(usable[..., None], uv - uv_desired, 0.0).reshape(N, 2 * n)
    enorm = np.sqrt(np.einsum("ij,ij->i", e, e))
    if mode == "desired":
        L = np.broadcast_to(pixel_interaction_matrices(uv_desired[None], Z_desired[None], intrinsics),
                            (N, 2 * n, 6))
    else:
        L = pixel_interaction_matrices(uv, depth, intrinsics)
        if mode == "mean":
            L = 0.5 * (L + pixel_interaction_matrices(uv_desired[None], Z_desired[None], intrinsics))
    rows = np.repeat(usable, 2, axis=1)
    L = np.where(rows[..., None], L, 0.0)
    n_dof = 3 if config.translation_only else 6
    if n_dof < 6:
        L = L[:, :, :n_dof]
    enough = (n_use >= config.min_points) & (n_use > 0)
    if solver == "normal":
        x, full_rank = _normal_solve(L, e)
    else:
        x, full_rank = _svd_solve(L, e, 2 * n_use)
    valid = enough & full_rank
    lam = gain(config, e, x)
    twist = np.zeros((N, 6))
    twist[:, :n_dof] = -(lam / config.dt)[:, None] * x
    twist[~valid] = 0.0
    twist, factor = saturate(twist, config.max_linear, config.max_angular)
    return BatchControl(twist, valid, enorm, lam, n_use, factor)


class BatchIBVS:
    """``IBVS`` for N observations: the settings and goal of one controller, applied to stacked
    observations (``compute(uv, visible, depth) -> BatchControl``).

    Args: as ``vsrl.control.ibvs.IBVS`` (config, intrinsics, uv_desired (n, 2), Z_desired
    (n,)), plus ``solver`` ("normal" or "svd", module docstring).
    """

    def __init__(self, config: IBVSConfig, intrinsics: Intrinsics, uv_desired: np.ndarray,
                 Z_desired: np.ndarray, solver: str = "normal"):
        if solver not in SOLVERS:
            raise ValueError(f"solver must be one of {SOLVERS}, got {solver!r}")
        self.config, self.intrinsics, self.solver = config, intrinsics, solver
        self.uv_desired = np.array(uv_desired, dtype=float)
        self.Z_desired = np.array(Z_desired, dtype=float)

    def compute(self, uv: np.ndarray, visible: np.ndarray, depth: np.ndarray) -> BatchControl:
        return ibvs(uv, visible, depth, self.uv_desired, self.Z_desired, self.intrinsics,
                    self.config, self.solver)
