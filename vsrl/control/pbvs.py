"""Position-based visual servoing, the straight-line variant (Chaumette & Hutchinson 2006, Part I, Section IV).

The camera pose is estimated from the four image points by PnP
(:func:`vsrl.vision.depth.pose_from_points`, as the ``"pnp"`` depth mode does), once for the
current image (``cMo``) and once for the desired image ``s*`` (``c*Mo``), both with the
controller's intrinsics and object model. The error is the current camera pose in the
desired camera frame, ``c*Mc = c*Mo (cMo)^-1 = (R, t)``:

    s = (t, theta u)  (6,),  s* = 0,   t = c*t_c [m],  theta u = log(R) [rad]

(ViSP's ``vpFeatureTranslation(cdMc)`` and ``vpFeatureThetaU(cdRc)``).

Control law, in our twist convention (twist ``[v, w]`` in the CURRENT optical frame c, applied
for ``dt`` by the exponential map ``oMc <- oMc exp(dt [v, w])``, so ``c*Mc`` moves the same
way, the desired frame being fixed):

* Continuous time (' = d/d time). ``(c*Mc)' = c*Mc [v, w]^``, i.e. ``t' = R v`` and
  ``(theta u)' = J_r^-1(theta u) w``. With ``v = -lam R^T t`` and ``w = -lam theta u``:
  ``t' = -lam t`` (the camera centre runs straight to the desired one) and, since
  ``J_r^-1(theta u) u = u``, ``(theta u)' = -lam theta u`` (about one fixed axis): the paper's
  ``v = -lam L^-1 e`` with ``L = diag(R, L_thetau)``.
* One iteration of the exponential map (what the plants apply). A twist held for ``dt``
  rotates by ``phi = w dt`` and translates by ``R J_l(phi) v dt`` in c*, where ``J_l`` is
  SO(3)'s left Jacobian (pinocchio's ``exp6``). Taking

      w = -(lam / dt) theta u,      v = -(lam / dt) J_l(phi)^-1 R^T t,      phi = -lam theta u

  gives exactly ``t <- (1 - lam) t`` and ``theta <- (1 - lam) theta`` about the fixed axis u:
  the camera centre moves along the straight line t -> 0 in discrete time too, and the pose
  error shrinks by ``(1 - lam)`` per iteration, the IBVS gain semantics (``vsrl.control.ibvs``:
  ``lam`` per iteration, twist ``-(lam/dt) ...``; ``lam = 1`` reaches the goal in one step).
  The correction ``J_l^-1`` differs from the identity by ``O(lam theta)``.

Saturation (:func:`vsrl.control.ibvs.saturate`, one common factor ``f``) scales the gain:
the twist is recomputed with ``f lam``, so a saturated step stays on the line (shorter).
Because ``|J_l(phi)^-1 x|`` grows with ``|phi|``, the recomputed twist is within the bounds.

Disturbances act on the pose estimates, as they act on IBVS through its features and ``L``:

* pixel noise enters PnP with the measured points;
* calibration error: both poses use the controller's (wrong) intrinsics; at ``s = s*`` the
  two estimates coincide, so the servo still ends at the desired pose. On the way the
  estimate is distorted (the paper's 10 % aspect error makes the fronto-parallel target look
  tilted by ~20 deg), the path bends and one mode converges slower than ``1 - lam``;
* modelling (depth) error ``depth.factor = k``: the controller's object model is ``k`` times
  the true target (a wrong object size). PnP on it returns ``(R, k t)`` for the true
  ``(R, t)`` (same pixels), so every PnP depth is ``k Z`` (the depth estimator's
  ``Z_hat = k Z``) and the estimated ``c*t_c`` is ``k`` times the true one while ``R`` is
  exact: the translation converges with the gain ``k lam`` instead of ``lam`` (still on the
  straight line), the rotation with ``lam``.

Points: PnP needs 4 visible points (IPPE on the coplanar target). Three points admit up to
four P3P solutions and nothing here could pick the right one, so PBVS stops (zero twist,
``valid`` False) with fewer than 4. PBVS ignores the observation's depths (``obs.depth``)
and the ``interaction`` and ``min_points`` settings, which concern Eq 5.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from vsrl.vision.camera import Intrinsics
from vsrl.vision.depth import pose_from_points
from vsrl.vision.exact import invert_pose

from .ibvs import IBVSConfig, saturate
from .observation import ControlInfo, ControlOutput, PBVSInfo, ServoObservation

#: Fewest visible points for a unique pose of the planar target (see the module docstring).
MIN_POINTS = 4


def _skew(a: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def left_jacobian_inverse(phi: np.ndarray) -> np.ndarray:
    """``J_l(phi)^-1`` (3, 3) of SO(3) for a rotation vector ``phi`` (3,) [rad], |phi| < 2 pi.

    ``exp6([v, w])`` translates by ``J_l(w) v`` (the ``V`` matrix of SE(3)'s exponential), and
    ``J_l^-1 = I - W/2 + (1/theta^2 - (1 + cos theta) / (2 theta sin theta)) W^2``, ``W = [phi]x``.
    """
    phi = np.asarray(phi, dtype=float)
    theta = float(np.linalg.norm(phi))
    W = _skew(phi)
    if theta < 1e-5:
        c = 1.0 / 12.0 + theta ** 2 / 720.0  # the series of the coefficient above
    else:
        c = 1.0 / theta ** 2 - (1.0 + math.cos(theta)) / (2.0 * theta * math.sin(theta))
    return np.eye(3) - 0.5 * W + c * (W @ W)


def theta_u(R: np.ndarray) -> np.ndarray:
    """Rotation vector ``theta u`` (3,) [rad] of a rotation matrix (3, 3), theta in [0, pi].

    ``R = cos(theta) I + sin(theta) [u]x + (1 - cos(theta)) u u^T``: the skew part gives
    ``sin(theta) u``, the trace ``cos(theta)``. Written out because ``cv2.Rodrigues`` returns
    zero below ~1e-5 rad, which would stop the (1 - lam) decay short of the goal. Past 90 deg
    the axis comes from the symmetric part, ``u u^T = (S - cos(theta) I) / (1 - cos(theta))``,
    which stays accurate up to theta = pi where ``sin(theta)`` vanishes.
    """
    R = np.asarray(R, dtype=float)
    w = 0.5 * np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])  # sin(theta) u
    s = float(np.linalg.norm(w))
    c = float(np.clip(0.5 * (np.trace(R) - 1.0), -1.0, 1.0))
    theta = math.atan2(s, c)
    if c >= 0.0:
        # theta / sin(theta) -> 1 + theta^2 / 6 as theta -> 0
        return w * (theta / s if s > 1e-12 else 1.0 + theta ** 2 / 6.0)
    uu = (0.5 * (R + R.T) - c * np.eye(3)) / (1.0 - c)
    i = int(np.argmax(np.diag(uu)))
    u = uu[:, i] / math.sqrt(uu[i, i])
    if u @ w < 0.0:
        u = -u
    return theta * u


class PBVS:
    """PBVS on the pose ``c*Mc`` estimated by PnP; see the module docstring for the law.

    Args:
        config: :class:`vsrl.control.ibvs.IBVSConfig`: ``lam`` (or ``adaptive``, evaluated
            on the pixel error norm |s - s*| of the visible points, so the [ibvs] settings
            mean the same), ``dt``, ``max_linear``, ``max_angular``, ``translation_only``
            (rotation held at zero; the centre still moves straight to the desired one).
        intrinsics: the camera model the controller believes (may be miscalibrated).
        uv_desired: shape (N, 2), desired pixels ``s*`` [px]; c*Mo is estimated from them.
        points_o: shape (N, 3), the target's points in the object frame o [m].
        object_scale: the controller's object model is ``object_scale * points_o`` (the
            modelling error ``depth.factor``), > 0.
        pnp_method: an OpenCV ``SOLVEPNP_*`` flag for the pose (``pose_from_points``), None for
            its own choice (IPPE on the coplanar points); a square tag's corners take
            ``SOLVEPNP_IPPE_SQUARE``.
    Raises:
        ValueError: bad shapes, or no pose from ``uv_desired``.
    """

    learner = None  # PBVS does not learn

    def __init__(self, config: IBVSConfig, intrinsics: Intrinsics, uv_desired: np.ndarray,
                 points_o: np.ndarray, object_scale: float = 1.0, pnp_method: int | None = None):
        self.config = config
        self.pnp_method = pnp_method
        self.intrinsics = intrinsics
        self.uv_desired = np.array(uv_desired, dtype=float)
        n = self.uv_desired.shape[0]
        if self.uv_desired.ndim != 2 or self.uv_desired.shape[1] != 2:
            raise ValueError(f"uv_desired must have shape (N, 2), got {self.uv_desired.shape}")
        if not np.all(np.isfinite(self.uv_desired)):
            raise ValueError("uv_desired must be finite")
        points_o = np.array(points_o, dtype=float)
        if points_o.shape != (n, 3):
            raise ValueError(f"points_o must have shape ({n}, 3), got {points_o.shape}")
        if not (math.isfinite(object_scale) and object_scale > 0):
            raise ValueError(f"object_scale must be positive and finite, got {object_scale!r}")
        self.object_scale = float(object_scale)
        #: (N, 3) the object model PnP uses [m] (scaled by the modelling error).
        self.model_o = self.object_scale * points_o
        cdMo = self.estimate_pose(self.uv_desired, np.ones(n, bool))
        if cdMo is None:
            raise ValueError("PnP found no desired pose c*Mo from uv_desired")
        #: 4x4 estimated pose of o in the desired camera frame (from s*, fixed).
        self.cdMo = cdMo

    def reset(self) -> None:
        """Nothing to forget: each iteration's pose comes from its own image."""

    def estimate_pose(self, uv: np.ndarray, mask: np.ndarray) -> np.ndarray | None:
        """``cMo`` (4, 4) of the object model from the pixels ``uv`` (N, 2) selected by
        ``mask`` (N,), with the controller's intrinsics; None if PnP fails.

        :func:`vsrl.vision.depth.pose_from_points` (IPPE + LM, as the depth mode) first. For
        images within ~1e-6 m of a fronto-parallel pose OpenCV's IPPE returns NaN (seen with
        OpenCV 5.1 on the exact goal image after 1483 iterations at lam = 0.008), which would
        stop the servo just short of the goal: SQPnP + LM then takes over.
        """
        cMo = pose_from_points(uv, mask, self.intrinsics, self.model_o, method=self.pnp_method)
        if cMo is not None:
            return cMo
        return pose_from_points(uv, mask, self.intrinsics, self.model_o, method=cv2.SOLVEPNP_SQPNP)

    def pose_error(self, cMo: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``c*Mc = c*Mo (cMo)^-1`` as (R (3, 3), t (3,) [m]) for an estimated ``cMo`` (4, 4)."""
        cdMc = self.cdMo @ invert_pose(cMo)  # the project's one rigid-pose inverse
        return cdMc[:3, :3], cdMc[:3, 3]

    def twist(self, R: np.ndarray, t: np.ndarray, lam: float) -> np.ndarray:
        """The twist (6,) [m/s, rad/s] whose exponential over ``dt`` takes ``t`` to
        ``(1 - lam) t`` and ``theta`` to ``(1 - lam) theta`` (module docstring)."""
        dt = self.config.dt
        tu = np.zeros(3) if self.config.translation_only else theta_u(R)
        phi = -lam * tu  # the rotation of this iteration, w dt
        twist = np.empty(6)
        twist[:3] = -(lam / dt) * (left_jacobian_inverse(phi) @ (R.T @ t))
        twist[3:] = phi / dt
        return twist

    def compute(self, obs: ServoObservation) -> ControlOutput:
        """Twist (6,) [m/s, rad/s] for this iteration.

        Fewer than 4 visible points, or a PnP failure, give a zero twist with ``valid`` False
        and the reason. ``info``: controller "pbvs" ("none" without a command), step 2, and a
        :class:`PBVSInfo` (estimated |t| and theta, pixel error norm, gain, points used,
        saturation factor, PnP reprojection RMS).
        """
        n_model = self.uv_desired.shape[0]
        if obs.n_points != n_model:
            raise ValueError(f"observation has {obs.n_points} points, controller expects {n_model}")
        mask = obs.visible
        n = obs.n_visible
        enorm = float(np.linalg.norm(obs.uv[mask] - self.uv_desired[mask])) if n else math.nan
        if n < MIN_POINTS:
            return ControlOutput.zero(False, f"too few points for PnP ({n} < {MIN_POINTS})",
                                      _info(PBVSInfo(error_norm=enorm, n_points=n)))
        visp = self.config.adaptive is not None and self.config.adaptive.norm == "visp"
        lam = math.nan if visp else self.config.gain(enorm)
        cMo = self.estimate_pose(obs.uv, mask)
        if cMo is None:
            return ControlOutput.zero(False, "PnP failed", _info(PBVSInfo(error_norm=enorm, lam=lam, n_points=n)))
        R, t = self.pose_error(cMo)
        if visp:
            # ViSP's vpServo evaluates vpAdaptiveGain on the task velocity before the gain;
            # for the pose features (t, theta u) that is [R^T t, theta u] [m, rad].
            tu = np.zeros(3) if self.config.translation_only else theta_u(R)
            lam = self.config.gain(enorm, velocity=np.concatenate([R.T @ t, tu]))
        reproj = self._reprojection_rms(cMo, obs.uv, mask)
        twist = self.twist(R, t, lam)
        _, factor = saturate(twist, self.config.max_linear, self.config.max_angular)
        if factor < 1.0:
            # A smaller gain rather than a scaled twist: the scaled twist's exponential would
            # leave the line by O(lam theta); f lam stays on it and is within the bounds.
            twist = self.twist(R, t, factor * lam)
            twist, extra = saturate(twist, self.config.max_linear, self.config.max_angular)
            factor *= extra  # 1 up to rounding (module docstring)
        info = PBVSInfo(translation_error=float(np.linalg.norm(t)),
                        rotation_error_deg=math.degrees(float(np.linalg.norm(theta_u(R)))),
                        error_norm=enorm, lam=lam, n_points=n, saturation=factor,
                        reprojection_px=reproj)
        return ControlOutput(twist, True, "", _info(info, True))

    def _reprojection_rms(self, cMo: np.ndarray, uv: np.ndarray, mask: np.ndarray) -> float:
        """RMS [px] of the PnP fit over the used points (noise and calibration error show here)."""
        P_c = self.model_o[mask] @ cMo[:3, :3].T + cMo[:3, 3]
        residual = self.intrinsics.project(P_c) - uv[mask]
        return float(np.sqrt(np.mean(np.sum(residual ** 2, axis=1))))

    def command(self, uv, visible=None) -> np.ndarray:
        """The PBVS twist for pixels the caller measured (as ViSP's ``vpServo`` on a pose
        feature): PnP on ``uv``, then the law of the module docstring.

        Args:
            uv: (N, 2) measured pixels ``s`` [px], or a :class:`ServoObservation` (then
                ``visible`` must be None; its depths are ignored, as in :meth:`compute`).
            visible: (N,) bool; default every point whose ``uv`` is finite.
        Returns:
            The twist (6,) ``[vx, vy, vz, wx, wy, wz]`` [m/s, rad/s] in the camera's optical
            frame, to hold for ``config.dt`` (zeros when :meth:`compute` finds no valid
            command, e.g. fewer than 4 points; call that for the reason).
        """
        if isinstance(uv, ServoObservation):
            if visible is not None:
                raise ValueError("give visible in the ServoObservation, not beside it")
            return self.compute(uv).twist
        n = self.uv_desired.shape[0]
        uv = np.asarray(uv, dtype=float)
        visible = np.isfinite(uv).all(axis=1) if visible is None else visible
        return self.compute(ServoObservation(uv, visible, np.full(n, math.nan))).twist


def _info(details: PBVSInfo, valid: bool = False) -> ControlInfo:
    return ControlInfo(controller="pbvs" if valid else "none", pbvs=details)
