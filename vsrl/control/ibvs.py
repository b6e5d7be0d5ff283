"""Image-based visual servoing on point features (paper Eqs 1-5).

Control law (Eq 5): ``v_c = -lambda L_e^+ e`` with ``e = s - s*`` in pixels and
``L_e`` the estimated pixel interaction matrix (``vsrl.vision.interaction``). An adaptive
``lambda`` (:class:`AdaptiveGain`, ViSP's ``vpAdaptiveGain``) is evaluated on the pixel error
norm or, with ``norm = "visp"``, on ``||L_e^+ e||_inf`` as ViSP's ``vpServo`` does;
:func:`adaptive_gain_law` and :func:`gain_argument` are the law for batched callers too.

``lambda`` is a gain *per control iteration* (Table 1: 0.008): one iteration moves
the camera by ``-lambda L^+ e``, so the twist sent for ``dt`` seconds is
``-(lambda / dt) L^+ e``. With exact features and depths the error then shrinks by
the factor ``(1 - lambda)`` per iteration (to first order).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from vsrl.vision.camera import Intrinsics
from vsrl.vision.interaction import MODES, estimate_interaction_matrix

from vsrl.util import checks as _checks
from vsrl.util.clock import PAPER_CONTROL_DT
from vsrl.util.small_linalg import pinv_from_svd, thin_svd
from .observation import ControlInfo, ControlOutput, IBVSInfo, ServoObservation


#: What the adaptive gain is evaluated on (``ibvs.adaptive.norm``): "pixels", the Euclidean norm
#: of the pixel error |e| [px] (vsrl's original reading); "visp", the infinity norm of the
#: unit-gain velocity ||L^+ e||_inf, as ViSP's ``vpServo::computeControlLaw`` does.
GAIN_NORMS = ("pixels", "visp")


def adaptive_gain_law(x, lam_0: float, lam_inf: float, slope: float):
    """ViSP's ``vpAdaptiveGain`` law, on a float or elementwise on an array ``x`` >= 0.

    ``lambda(x) = (lam_0 - lam_inf) exp(-slope x / (lam_0 - lam_inf)) + lam_inf``: ``lam_0`` at
    ``x = 0``, ``lam_inf`` as ``x -> inf``, slope ``-slope`` at 0 (ViSP's ``lambda'_0``, here
    with its sign dropped). ``x`` is whatever :data:`GAIN_NORMS` says; batched callers
    (``vsrl.control.batch_ibvs``) pass an (N,) array and get (N,) gains.
    """
    span = lam_0 - lam_inf
    if isinstance(x, np.ndarray):
        return span * np.exp(-slope * x / span) + lam_inf
    # math.exp on a Python float: the scalar loop's value, bit for bit as before the array form.
    return span * math.exp(-slope * x / span) + lam_inf


def gain_argument(norm: str, error, velocity):
    """The ``x`` of :func:`adaptive_gain_law` for ``norm`` (one of :data:`GAIN_NORMS`).

    Args:
        error: the pixel error ``e = s - s*`` [px], shape (..., 2n) (the used points' rows).
        velocity: the unit-gain velocity ``L^+ e``, shape (..., n_dof) ([m, rad] per unit of
            gain; the twist is ``-(lambda / dt)`` times it), only read for "visp".
    Returns:
        A float for 1-D inputs, else an array over the leading axes.
    """
    if norm == "pixels":
        e = np.asarray(error)
        if e.ndim == 1:
            return math.sqrt(e.dot(e))
        return np.sqrt(np.einsum("...i,...i->...", e, e))
    if norm == "visp":
        v = np.abs(np.asarray(velocity))
        return float(v.max()) if v.ndim == 1 else v.max(axis=-1)
    raise ValueError(f"norm must be one of {GAIN_NORMS}, got {norm!r}")


@dataclass(frozen=True)
class AdaptiveGain:
    """ViSP-style gain that grows as the error shrinks (per iteration, dimensionless).

    ``lambda(x) = (lam_0 - lam_inf) exp(-slope x / (lam_0 - lam_inf)) + lam_inf``
    (:func:`adaptive_gain_law`, ViSP's ``vpAdaptiveGain(lambda_0, lambda_inf, lambda'_0)``).

    ViSP's gains are per second and its twist is ``-lambda L^+ e``; here they are per
    iteration (``lambda_visp * dt``): ``vpAdaptiveGain(4, 0.4, 30)`` at ViSP's 0.04 s period is
    ``(0.16, 0.016, 1.2)`` with ``norm = "visp"``.

    Attributes:
        lam_0: gain at zero error, > lam_inf.
        lam_inf: gain for a very large error, > 0.
        slope: d lambda / dx at x = 0 (with the sign dropped), per unit of x, > 0: per pixel
            for "pixels", per metre (or radian) of unit-gain motion for "visp".
        norm: what ``x`` is, one of :data:`GAIN_NORMS` (default "pixels": ``x = |e|`` [px],
            vsrl's original reading). "visp": ``x = ||L^+ e||_inf``, the infinity norm of the
            twist at unit gain, as ``vpServo::computeControlLaw`` evaluates ``lambda(e1)`` on
            ``e1 = J^+ e`` (``vpAdaptiveGain::operator()(const vpColVector&)``). That norm does
            not depend on the image units: with fu = fv, ``L_px^+ e_px = L_xy^+ e_xy``.
    """

    lam_0: float
    lam_inf: float
    slope: float
    norm: str = "pixels"

    def __post_init__(self) -> None:
        _checks.positive("lam_inf", self.lam_inf)
        _checks.positive("slope", self.slope)
        if _checks.real("lam_0", self.lam_0) <= self.lam_inf:
            raise _checks.SettingError("lam_0", self.lam_0, f"must be > lam_inf ({self.lam_inf!r})")
        if self.lam_0 > 1.0:
            raise _checks.SettingError("lam_0", self.lam_0, "must be <= 1 (a per-iteration gain)")
        _checks.choice("norm", self.norm, GAIN_NORMS)

    def __call__(self, x: float) -> float:
        """The gain at ``x`` (:attr:`norm` says what ``x`` is)."""
        return adaptive_gain_law(x, self.lam_0, self.lam_inf, self.slope)


@dataclass(frozen=True)
class IBVSConfig:
    """IBVS settings: the task file's ``[ibvs]`` table (``vsrl.servo.config`` validates it
    into this class; each field is the key of the same name unless its metadata names another).

    Attributes:
        lam: constant gain per iteration, in (0, 1] (Table 1: 0.008). Ignored when
            ``adaptive`` is set.
        dt: control period [s], > 0 (a task passes its ``scene.control_dt``: no key of its own).
        interaction: which ``L_e`` estimate Eq 5 uses: "current", "desired" or "mean".
        max_linear: bound on |v| [m/s]; max_angular: bound on |w| [rad/s] (30 deg/s; the
            task key is ``max_angular_deg``, in deg/s).
        adaptive: optional :class:`AdaptiveGain` (or a tuple ``(lam_0, lam_inf, slope[, norm])``;
            in a task file the table ``[ibvs.adaptive]``, keys lam_0, lam_inf, slope, norm).
        translation_only: control (vx, vy, vz) only, rotation held at zero (the
            paper's experiments move the camera in position only).
        min_points: fewest visible points to servo on (3 for 6 DOF).
    """

    lam: float = 0.008
    dt: float = field(default=PAPER_CONTROL_DT, metadata={"key": None})  # from scene.control_dt
    interaction: str = "current"
    max_linear: float = 0.25
    max_angular: float = field(default=math.radians(30.0), metadata={"key": "max_angular_deg", "unit": "deg"})
    adaptive: AdaptiveGain | None = None
    translation_only: bool = False
    min_points: int = 3

    def __post_init__(self) -> None:
        if not 0.0 < _checks.real("lam", self.lam) <= 1.0:
            raise _checks.SettingError("lam", self.lam, "must be in (0, 1] (a per-iteration gain)")
        _checks.positive("dt", self.dt)
        _checks.choice("interaction", self.interaction, MODES)
        _checks.positive("max_linear", self.max_linear)
        _checks.positive("max_angular", self.max_angular)
        if self.adaptive is not None and not isinstance(self.adaptive, AdaptiveGain):
            try:
                gain = AdaptiveGain(*self.adaptive)
            except _checks.SettingError as err:
                raise _checks.SettingError(f"adaptive.{err.name}", err.value, err.requirement) from None
            except TypeError as exc:
                raise ValueError(f"adaptive must be (lam_0, lam_inf, slope[, norm]), got {self.adaptive!r}") from exc
            object.__setattr__(self, "adaptive", gain)
        _checks.boolean("translation_only", self.translation_only)
        _checks.integer("min_points", self.min_points, 1)

    def gain(self, error_norm: float, velocity=None) -> float:
        """The gain per iteration: ``lam``, or the adaptive gain at the pixel error norm
        ``error_norm`` [px] ("pixels") or at ``||velocity||_inf`` ("visp"; ``velocity`` is
        the unit-gain twist ``L^+ e``, (n_dof,), and must be given)."""
        if self.adaptive is None:
            return self.lam
        if self.adaptive.norm == "pixels":
            return self.adaptive(error_norm)
        if velocity is None:
            raise ValueError("ibvs.adaptive.norm = 'visp' evaluates the gain on the unit-gain "
                             "velocity L^+ e, which this controller does not provide")
        return self.adaptive(gain_argument("visp", None, velocity))


def saturate(twist: np.ndarray, max_linear: float, max_angular: float) -> tuple[np.ndarray, float]:
    """Scale a twist (6,) by one factor so |v| <= max_linear and |w| <= max_angular.

    One common factor keeps the direction of the whole 6-D twist, so the camera
    follows the same path as without saturation, only slower. Returns (twist, factor)
    (the input array itself when the factor is 1).
    """
    # sqrt(x . x), what np.linalg.norm computes for a vector, without its wrapper.
    v, w = twist[:3], twist[3:]
    lin = math.sqrt(v.dot(v))
    ang = math.sqrt(w.dot(w))
    factor = 1.0
    if lin > max_linear:
        factor = min(factor, max_linear / lin)
    if ang > max_angular:
        factor = min(factor, max_angular / ang)
    if factor == 1.0:
        return twist, factor
    return twist * factor, factor


class IBVS:
    """Eq 5 controller on the visible points.

    Args:
        config: :class:`IBVSConfig`.
        intrinsics: the camera model the controller believes (may be miscalibrated).
        uv_desired: shape (N, 2), desired pixels ``s*``.
        Z_desired: shape (N,), depths at the desired pose [m] (used by the "desired"
            and "mean" interaction modes).
    """

    def __init__(self, config: IBVSConfig, intrinsics: Intrinsics, uv_desired: np.ndarray,
                 Z_desired: np.ndarray):
        self.config = config
        self.intrinsics = intrinsics
        self.uv_desired = np.array(uv_desired, dtype=float)
        if self.uv_desired.ndim != 2 or self.uv_desired.shape[1] != 2:
            raise ValueError(f"uv_desired must have shape (N, 2), got {self.uv_desired.shape}")
        if not np.all(np.isfinite(self.uv_desired)):
            raise ValueError("uv_desired must be finite")
        self.Z_desired = np.array(Z_desired, dtype=float)
        if self.Z_desired.shape != (self.uv_desired.shape[0],):
            raise ValueError(f"Z_desired must have shape ({self.uv_desired.shape[0]},), got {self.Z_desired.shape}")
        if not np.all(self.Z_desired > 0):
            raise ValueError("Z_desired must be positive and finite")

    learner = None  # IBVS does not learn

    def reset(self) -> None:
        """Nothing to forget: Eq 5 has no state."""

    @property
    def n_dof(self) -> int:
        return 3 if self.config.translation_only else 6

    def usable(self, obs: ServoObservation) -> np.ndarray:
        """Mask (N,) of points Eq 5 can use: visible, and with a depth if the mode needs one."""
        return np.array(self._usable(obs), dtype=bool)

    def _usable(self, obs: ServoObservation) -> list[bool]:
        # On Python values: the handful of points costs less than four numpy calls.
        if self.config.interaction == "desired":
            return obs.visible.tolist()
        # 0 < z < inf is (z > 0) & isfinite(z); NaN fails both comparisons.
        return [v and 0.0 < z < math.inf for v, z in zip(obs.visible.tolist(), obs.depth.tolist())]

    def compute(self, obs: ServoObservation) -> ControlOutput:
        """Twist (6,) [m/s, rad/s] for this iteration; see the module docstring.

        Only the ``usable`` points enter: ``e`` and ``L`` are built from their rows alone,
        in the same order, so a point out of view changes nothing but the two rows it drops
        (three points give the 6 x 6 ``L`` of rank 6 away from degenerate configurations).
        Fewer than ``min_points`` usable points or a rank-deficient ``L`` give a zero twist
        with ``valid`` False.

        ``info``: controller "ibvs" ("none" without a command), step 2, and an
        :class:`IBVSInfo` (error norm over the used points, gain, rank and condition of the
        controlled columns of L, points used, saturation factor).
        """
        if obs.n_points != self.uv_desired.shape[0]:
            raise ValueError(f"observation has {obs.n_points} points, controller expects {self.uv_desired.shape[0]}")
        cfg = self.config
        usable = self._usable(obs)
        n = sum(usable)
        if n < cfg.min_points or n == 0:
            return ControlOutput.zero(False, "too few points", _info(IBVSInfo(n_points=n)))

        if n == len(usable):  # every point: no fancy-indexing copies
            uv, Z, uv_d, Z_d = obs.uv, obs.depth, self.uv_desired, self.Z_desired
        else:
            mask = np.array(usable, dtype=bool)
            uv, Z, uv_d, Z_d = obs.uv[mask], obs.depth[mask], self.uv_desired[mask], self.Z_desired[mask]
        error = (uv - uv_d).reshape(-1)
        enorm = math.sqrt(error.dot(error))  # = np.linalg.norm(error)
        L = estimate_interaction_matrix(cfg.interaction, uv, Z, uv_d, Z_d, self.intrinsics)
        n_dof = self.n_dof
        if n_dof < 6:
            L = L[:, :n_dof]
        # One SVD gives the rank, the condition and the pseudo-inverse.
        u, sv, vt = thin_svd(L)
        # numpy's default rank tolerance, applied once so rank and pinv agree.
        sv_list = sv.tolist()
        tol = sv_list[0] * max(L.shape) * _EPS if sv_list else 0.0
        rank = sum(x > tol for x in sv_list)
        # "visp" evaluates the gain on L^+ e, which a rank-deficient L does not give: NaN there.
        visp = cfg.adaptive is not None and cfg.adaptive.norm == "visp"
        lam = math.nan if visp else cfg.gain(enorm)
        condition = sv_list[0] / sv_list[-1] if sv_list[-1] > 0 else math.inf
        if rank < n_dof:
            return ControlOutput.zero(False, f"rank-deficient interaction matrix ({rank} < {n_dof})",
                                      _info(IBVSInfo(enorm, lam, rank, condition, n)))

        velocity = pinv_from_svd(u, sv, vt) @ error  # L^+ e, the twist at unit gain [m, rad]
        if visp:
            lam = cfg.gain(enorm, velocity)
        twist = np.zeros(6)
        twist[:n_dof] = -(lam / cfg.dt) * velocity
        twist, factor = saturate(twist, cfg.max_linear, cfg.max_angular)
        return ControlOutput(twist, True, "", _info(IBVSInfo(enorm, lam, rank, condition, n, factor), True))

    def command(self, uv, depth=None, visible=None) -> np.ndarray:
        """Eq 5 on features the caller measured, as ViSP's ``vpServo::computeControlLaw``.

        Args:
            uv: (N, 2) measured pixels ``s`` [px], or a :class:`ServoObservation` (then
                ``depth`` and ``visible`` must be None).
            depth: (N,) or a scalar, the estimated depths ``Z_hat`` [m] of the "current"
                interaction mode; default ``Z_desired``, the depth estimate given at build.
            visible: (N,) bool; default every point whose ``uv`` is finite.
        Returns:
            The twist (6,) ``[vx, vy, vz, wx, wy, wz]`` [m/s, rad/s] in the camera's optical
            frame, to hold for ``config.dt`` (zeros when :meth:`compute` finds no valid
            command; call that for the reason and the diagnostics).
        """
        if isinstance(uv, ServoObservation):
            if depth is not None or visible is not None:
                raise ValueError("give depth and visible in the ServoObservation, not beside it")
            return self.compute(uv).twist
        n = self.uv_desired.shape[0]
        uv = np.asarray(uv, dtype=float)
        depth = self.Z_desired if depth is None else np.broadcast_to(np.asarray(depth, dtype=float), (n,))
        visible = np.isfinite(uv).all(axis=1) if visible is None else visible
        return self.compute(ServoObservation(uv, visible, depth)).twist


_EPS = float(np.finfo(float).eps)



def _info(details: IBVSInfo, valid: bool = False) -> ControlInfo:
    return ControlInfo(controller="ibvs" if valid else "none", ibvs=details)
