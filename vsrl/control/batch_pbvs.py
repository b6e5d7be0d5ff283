"""PBVS (straight-line variant, ``vsrl.control.pbvs``) for N poses at once: pure functions on
stacked arrays.

The law of ``PBVS.twist`` and the saturation of ``PBVS.compute``, per member, from the pose
error ``c*Mc = (R, t)`` (the current camera in the desired camera's frame):

    w = -(lam / dt) theta u,   v = -(lam / dt) J_l(phi)^-1 R^T t,   phi = -lam theta u

which takes ``t`` to ``(1 - lam) t`` and ``theta`` to ``(1 - lam) theta`` in one iteration of the
exponential map; a saturated member (factor f < 1) is recomputed with ``f lam`` so it stays on
the straight line. The gain is ``IBVSConfig.gain`` of the pixel error norm over the visible
points, and fewer than 4 visible points give no command, as in ``PBVS.compute``.

The pose comes from the caller: the single PBVS estimates it by PnP on the measured pixels;
:func:`pose_error_from_poses` gives it from known camera poses (a perfect pose estimate, the
modelling error ``depth.factor`` scaling the translation as PnP on the scaled object model does).
"""

from __future__ import annotations

import numpy as np

from .batch_ibvs import BatchControl, gain, saturate
from .ibvs import IBVSConfig
from .pbvs import MIN_POINTS

_SERIES_BELOW = 1e-5  # as left_jacobian_inverse


def theta_u(R: np.ndarray) -> np.ndarray:
    """``vsrl.control.pbvs.theta_u`` per member: rotation vectors (N, 3) [rad], theta in [0, pi],
    of rotations (N, 3, 3) (skew part and trace; the symmetric part's axis past 90 deg)."""
    w = 0.5 * np.stack((R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]), axis=1)
    s = np.sqrt(np.einsum("ij,ij->i", w, w))
    c = np.clip(0.5 * (np.trace(R, axis1=1, axis2=2) - 1.0), -1.0, 1.0)
    theta = np.arctan2(s, c)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(s > 1e-12, theta / s, 1.0 + theta ** 2 / 6.0)
    out = w * ratio[:, None]
    obtuse = c < 0.0
    if obtuse.any():
        Ro, co, wo, to = R[obtuse], c[obtuse], w[obtuse], theta[obtuse]
        uu = (0.5 * (Ro + Ro.transpose(0, 2, 1)) - co[:, None, None] * np.eye(3)) / (1.0 - co)[:, None, None]
        i = np.argmax(np.diagonal(uu, axis1=1, axis2=2), axis=1)
        col = np.take_along_axis(uu, i[:, None, None].repeat(3, axis=1), axis=2)[:, :, 0]
        u = col / np.sqrt(np.take_along_axis(np.diagonal(uu, axis1=1, axis2=2), i[:, None], axis=1))
        u = np.where((np.einsum("ij,ij->i", u, wo) < 0.0)[:, None], -u, u)
        out[obtuse] = to[:, None] * u
    return out


def left_jacobian_inverse_apply(phi: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``J_l(phi)^-1 x`` per member for rotation vectors ``phi`` (N, 3) [rad] and vectors x (N, 3):
    ``x - [phi]x x / 2 + c [phi]x^2 x``, ``c = 1/theta^2 - (1 + cos theta) / (2 theta sin theta)``
    (series ``1/12 + theta^2/720`` below 1e-5), ``[phi]x^2 x = phi (phi . x) - theta^2 x``."""
    theta2 = np.einsum("ij,ij->i", phi, phi)
    theta = np.sqrt(theta2)
    small = theta < _SERIES_BELOW
    t = np.where(small, 1.0, theta)
    c = np.where(small, 1.0 / 12.0 + theta2 / 720.0,
                 1.0 / (t * t) - (1.0 + np.cos(t)) / (2.0 * t * np.sin(t)))
    px = np.einsum("ij,ij->i", phi, x)
    cross = np.stack((phi[:, 1] * x[:, 2] - phi[:, 2] * x[:, 1], phi[:, 2] * x[:, 0] - phi[:, 0] * x[:, 2],
                      phi[:, 0] * x[:, 1] - phi[:, 1] * x[:, 0]), axis=1)
    return x - 0.5 * cross + c[:, None] * (phi * px[:, None] - theta2[:, None] * x)


def pbvs_twist(R: np.ndarray, t: np.ndarray, lam: np.ndarray, config: IBVSConfig) -> np.ndarray:
    """``PBVS.twist`` per member: twists (N, 6) [m/s, rad/s] for pose errors c*Mc = (R (N, 3, 3),
    t (N, 3) [m]) and gains lam (N,)."""
    dt = config.dt
    tu = np.zeros_like(t) if config.translation_only else theta_u(R)
    phi = -lam[:, None] * tu
    twist = np.empty((len(t), 6))
    twist[:, :3] = -(lam / dt)[:, None] * left_jacobian_inverse_apply(phi, np.einsum("nji,nj->ni", R, t))
    twist[:, 3:] = phi / dt
    return twist


def pose_error_from_poses(oMc_R: np.ndarray, oMc_p: np.ndarray, desired_oMc: np.ndarray,
                          object_scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """c*Mc = (oMc*)^-1 oMc for camera poses oMc = (R (N, 3, 3), p (N, 3)) and the desired pose
    (4, 4), all in frame o; the translation scaled by ``object_scale`` (PnP on an object model
    ``object_scale`` times the true one returns ``k t``). (R (N, 3, 3), t (N, 3) [m])."""
    Rd, pd = desired_oMc[:3, :3], desired_oMc[:3, 3]
    R = Rd.T @ oMc_R
    t = (oMc_p - pd) @ Rd
    return R, object_scale * t


def pbvs(R: np.ndarray, t: np.ndarray, uv: np.ndarray, visible: np.ndarray,
         uv_desired: np.ndarray, config: IBVSConfig) -> BatchControl:
    """``PBVS.compute`` per member on given pose errors (R (N, 3, 3), t (N, 3) [m]): the gain from
    the pixel error norm over the visible points of uv (N, n, 2), no command with fewer than
    4 visible points, saturation by a smaller gain. ``BatchControl`` (``error_norm`` NaN with
    no point visible)."""
    visible = np.asarray(visible, dtype=bool)
    n_vis = visible.sum(axis=1)
    d = np.where(visible[..., None], uv - uv_desired, 0.0).reshape(len(visible), -1)
    enorm = np.where(n_vis > 0, np.sqrt(np.einsum("ij,ij->i", d, d)), np.nan)
    valid = n_vis >= MIN_POINTS
    if config.adaptive is not None and config.adaptive.norm != "pixels":
        raise ValueError("batched PBVS evaluates the adaptive gain on the pixel error norm only "
                         "(ibvs.adaptive.norm = 'pixels')")
    lam = gain(config, d)
    twist = pbvs_twist(R, t, lam, config)
    _, factor = saturate(twist, config.max_linear, config.max_angular)
    slow = factor < 1.0
    if slow.any():
        again = pbvs_twist(R[slow], t[slow], factor[slow] * lam[slow], config)
        again, extra = saturate(again, config.max_linear, config.max_angular)
        twist[slow] = again
        factor[slow] = factor[slow] * extra
    twist[~valid] = 0.0
    return BatchControl(twist, valid, enorm, lam, n_vis, factor)
