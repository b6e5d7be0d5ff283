"""The exact feature source and the pixel noise for N cameras at once, on stacked arrays.

The batched form of ``vsrl.vision.exact.ExactFeatures.measure`` (projection, Eq 6, and the
field-of-view test ``Intrinsics.inside``) and of ``vsrl.vision.disturbances.PixelNoise`` (one
generator per camera, drawing exactly the numbers the single noise draws), so that a batch of
free cameras measures what N single environments measure. Conventions: ``vsrl.vision.camera``
(optical frame x right, y down, z forward; pixel centres at integers).
"""

from __future__ import annotations

import numpy as np

from .camera import MIN_DEPTH, Intrinsics


def points_in_cameras(R: np.ndarray, p: np.ndarray, points_o: np.ndarray) -> np.ndarray:
    """(N, n, 3) [m]: the n points ``points_o`` (n, 3) of frame o in the optical frames of the N
    poses oMc = (R (N, 3, 3), p (N, 3)): ``P_c = R^T (P_o - p)``, written as row vectors."""
    return (points_o[None, :, :] - p[:, None, :]) @ R


def project(P_c: np.ndarray, intrinsics: Intrinsics) -> np.ndarray:
    """Eq 6 on (..., 3) points in the optical frame [m] -> (..., 2) pixels; NaN where
    ``Z <= MIN_DEPTH`` (behind or on the camera plane), as ``Intrinsics.project``."""
    X, Y, Z = P_c[..., 0], P_c[..., 1], P_c[..., 2]
    front = Z > MIN_DEPTH
    Zs = np.where(front, Z, 1.0)  # no division by ~0: those rows become NaN below
    uv = np.empty(P_c.shape[:-1] + (2,))
    uv[..., 0] = np.where(front, intrinsics.u0 + intrinsics.fu * (X / Zs), np.nan)
    uv[..., 1] = np.where(front, intrinsics.v0 + intrinsics.fv * (Y / Zs), np.nan)
    return uv


def inside(uv: np.ndarray, intrinsics: Intrinsics, margin_px: float = 0.0) -> np.ndarray:
    """(...) bool: pixels (..., 2) in ``[margin, W-1-margin] x [margin, H-1-margin]``, False for
    NaN (as ``Intrinsics.inside``: comparisons with NaN are False)."""
    u, v = uv[..., 0], uv[..., 1]
    return ((u >= margin_px) & (u <= intrinsics.width - 1 - margin_px)
            & (v >= margin_px) & (v <= intrinsics.height - 1 - margin_px))


def exact_features(R: np.ndarray, p: np.ndarray, points_o: np.ndarray, intrinsics: Intrinsics,
                   margin_px: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``ExactFeatures.measure`` for N poses: uv (N, n, 2) [px] (NaN where not visible),
    visible (N, n) bool (in front and inside the image), Z (N, n) [m] depths of every point
    (negative behind the camera)."""
    P_c = points_in_cameras(R, p, points_o)
    uv = project(P_c, intrinsics)
    visible = inside(uv, intrinsics, margin_px)
    uv[~visible] = np.nan
    return uv, visible, P_c[..., 2].copy()


class BatchPixelNoise:
    """N independent ``PixelNoise`` streams: member i adds ``sigma_px`` times the standard
    normals its own generator draws, in the single noise's order.

    ``PixelNoise.apply`` draws ``rng.normal(0, sigma, (n, 2))`` per measurement, which is
    ``0 + sigma * z`` for the generator's next 2n standard normals ``z`` (NumPy's ``normal`` is
    ``loc + scale * standard_normal``, one draw after another). Each member's generator therefore
    fills a block of ``block`` measurements at once, and a measurement takes the member's next
    row: the numbers of the single noise seeded the same, with a Python loop once per ``block``
    measurements instead of once per camera and measurement.

    Args:
        sigma_px: standard deviation [px] per coordinate, >= 0 (0: no draws at all, as the
            single noise, which then leaves its generator untouched).
        n_members: N; n_points: n.
        block: measurements drawn per refill.
    """

    def __init__(self, sigma_px: float, n_members: int, n_points: int, block: int = 32):
        self.sigma_px = float(sigma_px)
        if not (self.sigma_px >= 0.0 and np.isfinite(self.sigma_px)):
            raise ValueError(f"sigma_px must be finite and >= 0, got {sigma_px!r}")
        self.block = int(block)
        self.n_points = int(n_points)
        self.rngs: list[np.random.Generator | None] = [None] * int(n_members)
        self._buf = np.empty((n_members, self.block, self.n_points, 2)) if self.sigma_px > 0 else None
        self._next = np.full(n_members, self.block, dtype=np.int64)  # empty: refill on first use

    def seed(self, member: int, rng: np.random.Generator) -> None:
        """Member ``member`` draws from ``rng`` from now on (its buffered numbers dropped)."""
        if not isinstance(rng, np.random.Generator):
            raise ValueError("rng must be a numpy.random.Generator")
        self.rngs[member] = rng
        self._next[member] = self.block

    def draw(self, members: np.ndarray) -> np.ndarray:
        """(len(members), n, 2) [px]: the next noise of each listed member (an index array)."""
        members = np.asarray(members, dtype=np.int64)
        if self._buf is None:
            return np.zeros((len(members), self.n_points, 2))
        nxt = self._next[members]
        for m in members[nxt >= self.block].tolist():  # once every `block` measurements
            self._buf[m] = self.rngs[m].standard_normal((self.block, self.n_points, 2))
            self._next[m] = 0
        nxt = self._next[members]
        self._next[members] = nxt + 1
        return self.sigma_px * self._buf[members, nxt]

    def take(self, members: np.ndarray) -> None:
        """Keep only the listed members, in that order (a batch that drops finished members)."""
        members = np.asarray(members, dtype=np.int64)
        self.rngs = [self.rngs[m] for m in members.tolist()]
        self._next = self._next[members]
        if self._buf is not None:
            self._buf = self._buf[members]
