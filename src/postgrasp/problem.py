"""The problem model: immutable, validated nouns of the method.

Every class here checks its values on construction and raises
:class:`~postgrasp.errors.ConfigError` naming the field (as it is spelled in a
config file) and the value.  Angles are in degrees.

Shapes: ``sigma`` is (A, M) for A actions over M motors, ``mu`` is (A, D) for
D pose axes.

The field defaults are the paper's values (Table 1, Section 2.3); a config
file's defaults are these same defaults (:mod:`postgrasp.io.config` reads
them from the fields), and :func:`postgrasp.presets.paper_config` adds only
what is specific to the paper's hand.  Defaults that depend on the problem's
size are class methods: :meth:`MotorRange.default_initial`,
:meth:`Task.default_threshold`.

One file for all the nouns (over 400 lines): they are one cohesive thing, the
problem a Config describes, validated together (Config checks their shapes
against each other).
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from typing import ClassVar

import numpy as np

from .adapt import OnlineSpec
from .errors import ConfigError
from .validation import MAX_HORIZON, MAX_STEPS
from .validation import bounded as _bounded
from .validation import array as _array
from .validation import choice as _choice
from .validation import is_numeric as _is_numeric
from .validation import names as _names
from .validation import number as _number
from .validation import pose as check_pose
from .validation import tolist as _tolist

__all__ = [
    "ActionSet",
    "EffectTable",
    "MotorRange",
    "GraspFloor",
    "CostWeights",
    "Task",
    "PlantSpec",
    "Config",
]


# ----------------------------------------------------------------------------- nouns


@dataclass(frozen=True, eq=False)
class ActionSet:
    """A finite set of normalised motor-reference increments.

    Parameters
    ----------
    sigma : array_like, shape (A, M)
        Row ``a`` is the normalised increment of action ``a``; the increment in
        degrees is ``step * sigma[a]``.
    step : float
        The basic action step δ in degrees (> 0).
    names : sequence of str, optional
        Action names, default ``a0 .. a{A-1}``.
    motors : sequence of str, optional
        Motor names, default ``m0 .. m{M-1}``.
    """

    sigma: np.ndarray
    step: float = 3.0
    names: tuple[str, ...] | None = None
    motors: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        sigma = _array("actions.sigma", self.sigma, 2)
        object.__setattr__(self, "sigma", sigma)
        object.__setattr__(self, "step", _number("actions.step", self.step, positive=True))
        object.__setattr__(self, "names", _names("actions.names", self.names, sigma.shape[0], "a"))
        object.__setattr__(self, "motors", _names("actions.motors", self.motors, sigma.shape[1], "m"))

    @property
    def n_actions(self) -> int:
        """Number of actions A."""
        return int(self.sigma.shape[0])

    @property
    def n_motors(self) -> int:
        """Number of motors M."""
        return int(self.sigma.shape[1])

    @property
    def increments(self) -> np.ndarray:
        """Increments in degrees, ``step * sigma``, shape (A, M)."""
        return self.step * self.sigma

    def opposites(self) -> np.ndarray | None:
        """Index of each action's exact opposite (``sigma[b] == -sigma[a]``), or None.

        Returns an int array of shape (A,) when every action has an exact
        opposite in ``sigma`` (the zero action is its own), else None.
        """
        out = np.empty(self.n_actions, dtype=int)
        for a in range(self.n_actions):
            match = np.flatnonzero(np.all(self.sigma == -self.sigma[a], axis=1))
            if match.size == 0:
                return None
            out[a] = match[0]
        return out


@dataclass(frozen=True, eq=False)
class EffectTable:
    """The action-effect table: the nominal pose change of each action.

    Parameters
    ----------
    mu : array_like, shape (A, D)
        Row ``a`` is the predicted change of the pose (degrees) when action
        ``a`` is executed.
    axes : sequence of str, optional
        Pose axis names, default ``("tilt",)`` for D = 1 and
        ``("tilt", "rotation")`` for D = 2.
    jacobian : array_like, shape (A, D, M), optional
        Makes the effects state-dependent (linear in the motor references):
        the effect of action a executed at references m is
        ``mu[a] + jacobian[a] @ (m - reference)``.  None (default): a
        constant table, as in the paper.
    reference : array_like, shape (M,), optional
        The references at which ``mu`` holds; required with ``jacobian``.
    """

    mu: np.ndarray
    axes: tuple[str, ...] | None = None
    jacobian: np.ndarray | None = None
    reference: np.ndarray | None = None

    def __post_init__(self) -> None:
        mu = _array("effects.mu", self.mu, 2)
        object.__setattr__(self, "mu", mu)
        default = {1: ("tilt",), 2: ("tilt", "rotation"), 3: ("tilt", "rotation", "twist")}
        axes = self.axes if self.axes is not None else default.get(mu.shape[1])
        object.__setattr__(self, "axes", _names("effects.axes", axes, mu.shape[1], "s"))
        if self.jacobian is not None:
            jac = _array("effects.jacobian", self.jacobian, 3)
            if jac.shape[:2] != mu.shape:
                raise ConfigError(
                    "effects.jacobian", _tolist(self.jacobian),
                    f"must have shape ({mu.shape[0]}, {mu.shape[1]}, motors), one D x M matrix per action",
                )
            if self.reference is None:
                raise ConfigError("effects.reference", None, "is required with effects.jacobian")
            ref = _array("effects.reference", self.reference, 1)
            if ref.shape[0] != jac.shape[2]:
                raise ConfigError("effects.reference", _tolist(self.reference), f"must have {jac.shape[2]} entries")
            object.__setattr__(self, "jacobian", jac)
            object.__setattr__(self, "reference", ref)
        elif self.reference is not None:
            raise ConfigError("effects.reference", _tolist(self.reference), "is only used with effects.jacobian")

    @property
    def constant(self) -> bool:
        """True for a constant table (no jacobian): the paper's model."""
        return self.jacobian is None

    def delta(self, motors: np.ndarray, action: np.ndarray) -> np.ndarray:
        """Predicted pose changes of ``action`` (N,) executed at ``motors`` (N, M), shape (N, D)."""
        if self.jacobian is None:
            return self.mu[action]
        return self.mu[action] + np.einsum("ndm,nm->nd", self.jacobian[action], motors - self.reference)

    def max_step(self, Q: np.ndarray, lower: float, upper: float) -> float:
        """An upper bound on ‖delta‖_Q over all actions and all references in [lower, upper]."""
        def qnorm(v):
            return np.sqrt(np.maximum(np.einsum("...d,de,...e->...", v, Q, v), 0.0))

        bound = qnorm(self.mu)  # (A,)
        if self.jacobian is not None:
            span = np.maximum(np.abs(lower - self.reference), np.abs(upper - self.reference))  # (M,)
            cols = qnorm(np.swapaxes(self.jacobian, 1, 2))  # (A, M): ‖J_a[:, j]‖_Q
            bound = bound + cols @ span
        return float(bound.max())

    @property
    def n_actions(self) -> int:
        """Number of actions A (rows)."""
        return int(self.mu.shape[0])

    @property
    def n_axes(self) -> int:
        """Number of pose axes D (columns)."""
        return int(self.mu.shape[1])


#: Tolerance (degrees) of :meth:`MotorRange.contains`: none.  Every party computes a next reference
#: with the same floating-point expression (m + δσ executed, m_k + δ Σσ predicted, see docs/design.md),
#: so planner, plants and calibration agree on the closed range [lower, upper] to the bit; a
#: tolerance would only let references leave the range by a rounding error.
RANGE_TOLERANCE = 0.0


@dataclass(frozen=True, eq=False)
class MotorRange:
    """Motor-reference limits, initial references and the limit margin.

    Parameters
    ----------
    lower, upper : float
        The allowable range of every motor reference, degrees, ``lower < upper``.
    initial : array_like, shape (M,)
        Initial references m₀, inside the range.
    margin : float
        The margin ``c`` of P_lim in degrees (> 0, at most half the range).
    """

    lower: float = 0.0
    upper: float = 90.0
    initial: np.ndarray = field(default_factory=lambda: MotorRange.default_initial(5))
    margin: float = 3.0

    #: The initial reference of every motor by default (degrees): the middle of the paper's range.
    INITIAL: ClassVar[float] = 45.0

    @classmethod
    def default_initial(cls, n_motors: int) -> np.ndarray:
        """The default initial references of ``n_motors`` motors, shape (n_motors,)."""
        return np.full(n_motors, cls.INITIAL)

    def __post_init__(self) -> None:
        lower = _number("motors.lower", self.lower)
        upper = _number("motors.upper", self.upper)
        if not lower < upper:
            raise ConfigError("motors.upper", self.upper, f"must be greater than motors.lower = {lower:g}")
        initial = _array("motors.initial", self.initial, 1)
        bad = np.flatnonzero((initial < lower) | (initial > upper))
        if bad.size:
            raise ConfigError(
                f"motors.initial[{bad[0]}]", float(initial[bad[0]]), f"must lie in [{lower:g}, {upper:g}]"
            )
        margin = _number("motors.margin", self.margin, positive=True)
        if margin > (upper - lower) / 2:
            raise ConfigError("motors.margin", self.margin, "must be at most half the motor range")
        object.__setattr__(self, "lower", lower)
        object.__setattr__(self, "upper", upper)
        object.__setattr__(self, "initial", initial)
        object.__setattr__(self, "margin", margin)

    def contains(self, motors, inset: float = 0.0):
        """Whether references lie in the range: the one motor-range feasibility check.

        Parameters
        ----------
        motors : array_like, shape (..., M)
            Motor references (or any references along the last axis, e.g. one
            motor's trajectory (T, H)), degrees.
        inset : float
            Shrinks the range to [lower + inset, upper − inset] (e.g. one step inside).

        Returns
        -------
        ndarray of bool, shape (...)
            True where every entry along the last axis lies in the (shrunk) closed
            range, within :data:`RANGE_TOLERANCE`.
        """
        x = np.asarray(motors)
        tol = RANGE_TOLERANCE
        return ((x >= self.lower + inset - tol) & (x <= self.upper - inset + tol)).all(axis=-1)


@dataclass(frozen=True, eq=False)
class GraspFloor:
    """The grasp-margin definition of P_stab: closure floors on support motors.

    Parameters
    ----------
    support : sequence of int
        Indices of the support motors (ring and pinky in the paper).
    floor : array_like, shape (len(support),)
        Closure floor ``g_j`` (degrees) of each support motor.
    margin_effect : array_like, shape (A,) or (A, K), optional
        A predictive grasp margin (beyond the paper): the change of the
        plant's K margin quantities (``Observation.info["margin"]``) per action,
        e.g. identified by :func:`postgrasp.calibration.calibrate`.  With it,
        P_stab also penalises the predicted margin ĝ_h = g_k + Σ_{j<h} ν_{a_j}
        below ``margin_min``: λ_s Σ_h Σ_k (max(0, margin_min − ĝ_h)/margin_scale)².
    margin_min : array_like, shape (K,)
        The margin to keep (required with ``margin_effect``).
    margin_scale : array_like, shape (K,)
        The margin shortfall that costs as much as one δ below a closure floor; default 1.
    margin_key : str
        Which entry of the plant's ``Observation.info`` holds the K margins
        (default ``"margin"``; e.g. ``"normal_force"`` for per-finger forces).
    margin_anchors : array_like, shape (N, M), optional
        A state-dependent margin model: the motor references of N anchor states
        (a calibration's start states).  With it, each decision predicts with
        ν(m_k) = :meth:`margin_at` (m_k), the anchors' per-action changes
        weighted by a Gaussian kernel in the references, instead of
        ``margin_effect``; within the horizon ν(m_k) is constant, so every
        search is exact for the model in force at that decision.
    margin_anchor_effect : array_like, shape (N, A, K)
        The change of the K margins per action observed at each anchor
        (required with ``margin_anchors``).
    margin_bandwidth : float
        The kernel's width in degrees of motor reference (> 0; required with
        ``margin_anchors``).  Far from every anchor the nearest one decides.
    """

    support: tuple[int, ...] = ()
    floor: np.ndarray = field(default_factory=lambda: np.zeros(0))
    margin_effect: np.ndarray | None = None
    margin_min: np.ndarray | None = None
    margin_scale: np.ndarray | None = None
    margin_key: str = "margin"
    margin_anchors: np.ndarray | None = None
    margin_anchor_effect: np.ndarray | None = None
    margin_bandwidth: float | None = None

    @property
    def predictive(self) -> bool:
        """True when a predictive margin model is configured."""
        return self.margin_effect is not None

    @property
    def n_margins(self) -> int:
        """K, the number of margin quantities (0 without a model)."""
        return 0 if self.margin_effect is None else int(self.margin_effect.shape[1])

    @property
    def state_dependent(self) -> bool:
        """True when the margin model depends on the motor references (``margin_anchors``)."""
        return self.margin_anchors is not None

    def margin_at(self, motors) -> np.ndarray:
        """ν(m), shape (A, K): the per-action margin changes predicted at the references ``motors`` (M,).

        The anchors' observed changes weighted by exp(−‖m − m_n‖² / (2 b²)), b the
        bandwidth; the weights are taken relative to the nearest anchor, so far
        from all of them the nearest one decides (no extrapolation).  Without
        anchors: ``margin_effect``.
        """
        if self.margin_anchors is None:
            return self.margin_effect
        d2 = np.square(self.margin_anchors - np.asarray(motors, dtype=float)[None, :]).sum(axis=1)
        w = np.exp(-0.5 * (d2 - d2.min()) / self.margin_bandwidth ** 2)
        return np.tensordot(w / w.sum(), self.margin_anchor_effect, axes=1)

    def at(self, nu: np.ndarray) -> "GraspFloor":
        """This definition with the constant model ``nu`` (A, K) and no anchors: one decision's model.

        Not validated again (``nu`` comes from :meth:`margin_at` of a validated model).
        """
        out = object.__new__(GraspFloor)
        out.__dict__.update(self.__dict__)
        nu = np.array(nu, dtype=float)
        nu.setflags(write=False)
        for name, value in (("margin_effect", nu), ("margin_anchors", None), ("margin_anchor_effect", None),
                            ("margin_bandwidth", None)):
            object.__setattr__(out, name, value)
        return out

    def _check_anchors(self, K: int) -> None:
        names = ("margin_anchors", "margin_anchor_effect", "margin_bandwidth")
        if self.margin_anchors is None:
            for name in names[1:]:
                if getattr(self, name) is not None:
                    raise ConfigError(f"grasp.{name}", _tolist(getattr(self, name)), "is only used with grasp.margin_anchors")
            return
        if self.margin_effect is None:
            raise ConfigError("grasp.margin_anchors", "...", "needs grasp.margin_effect (the model at the grasp)")
        anchors = np.array(self.margin_anchors, dtype=float) if _is_numeric(self.margin_anchors) else None
        if anchors is None or anchors.ndim != 2 or anchors.shape[0] == 0 or not _bounded(anchors):
            raise ConfigError("grasp.margin_anchors", _tolist(self.margin_anchors),
                              "must be a non-empty list of rows of motor references, finite within ±1e+09")
        N = anchors.shape[0]
        A = self.margin_effect.shape[0]
        if self.margin_anchor_effect is None:
            raise ConfigError("grasp.margin_anchor_effect", None, "is required with grasp.margin_anchors")
        eff = np.array(self.margin_anchor_effect, dtype=float) if _is_numeric(self.margin_anchor_effect) else None
        if eff is not None and eff.ndim == 2 and K == 1:
            eff = eff[:, :, None]
        if eff is None or eff.shape != (N, A, K) or not _bounded(eff):
            raise ConfigError("grasp.margin_anchor_effect", _tolist(self.margin_anchor_effect),
                              f"must have shape ({N}, {A}, {K}): per anchor, per action, the change of each margin "
                              "(finite within ±1e+09)")
        if self.margin_bandwidth is None:
            raise ConfigError("grasp.margin_bandwidth", None, "is required with grasp.margin_anchors")
        bw = _number("grasp.margin_bandwidth", self.margin_bandwidth, positive=True)
        for arr in (anchors, eff):
            arr.setflags(write=False)
        object.__setattr__(self, "margin_anchors", anchors)
        object.__setattr__(self, "margin_anchor_effect", eff)
        object.__setattr__(self, "margin_bandwidth", bw)

    def _check_margin(self) -> None:
        if self.margin_effect is None:
            self._check_anchors(0)
            for name in ("margin_min", "margin_scale"):
                if getattr(self, name) is not None:
                    raise ConfigError(f"grasp.{name}", _tolist(getattr(self, name)), "is only used with grasp.margin_effect")
            return
        eff = np.array(self.margin_effect, dtype=float) if _is_numeric(self.margin_effect) else None
        if eff is None or eff.ndim not in (1, 2) or eff.size == 0 or not _bounded(eff):
            raise ConfigError("grasp.margin_effect", _tolist(self.margin_effect),
                              "must be finite numbers within ±1e+09, one per action (or one row of K per action)")
        eff = eff.reshape(eff.shape[0], -1)
        K = eff.shape[1]
        if self.margin_min is None:
            raise ConfigError("grasp.margin_min", None, "is required with grasp.margin_effect")
        gmin = np.array(self.margin_min, dtype=float).reshape(-1) if _is_numeric(self.margin_min) else None
        if gmin is None or gmin.shape != (K,) or not _bounded(gmin):
            raise ConfigError("grasp.margin_min", _tolist(self.margin_min), f"must be {K} finite numbers within ±1e+09")
        scale = np.ones(K) if self.margin_scale is None else (
            np.array(self.margin_scale, dtype=float).reshape(-1) if _is_numeric(self.margin_scale) else None)
        if scale is None or scale.shape != (K,) or not _bounded(scale) or np.any(scale <= 0):
            raise ConfigError("grasp.margin_scale", _tolist(self.margin_scale), f"must be {K} numbers > 0 and <= 1e+09")
        for arr in (eff, gmin, scale):
            arr.setflags(write=False)
        object.__setattr__(self, "margin_effect", eff)
        object.__setattr__(self, "margin_min", gmin)
        object.__setattr__(self, "margin_scale", scale)
        self._check_anchors(K)

    def __post_init__(self) -> None:
        if not isinstance(self.margin_key, str) or not self.margin_key:
            raise ConfigError("grasp.margin_key", self.margin_key, "must be a non-empty string")
        self._check_margin()
        support = tuple(_number("grasp.support", s, integer=True, lo=0) for s in self.support)
        if len(set(support)) != len(support):
            raise ConfigError("grasp.support", list(self.support), "must not repeat a motor")
        floor = np.array(self.floor, dtype=float).reshape(-1)
        if floor.shape != (len(support),):
            raise ConfigError("grasp.floor", self.floor, f"must have {len(support)} entries, one per support motor")
        if not _bounded(floor):
            raise ConfigError("grasp.floor", self.floor, "must contain only finite numbers within ±1e+09")
        floor.setflags(write=False)
        object.__setattr__(self, "support", support)
        object.__setattr__(self, "floor", floor)


@dataclass(frozen=True)
class CostWeights:
    """The weights λ of eq. (4); all >= 0.

    Attributes
    ----------
    pose : float
        λ_e, pose error.
    magnitude : float
        λ_θ, action magnitude.
    limit : float
        λ_l, motor-limit margin P_lim.
    stability : float
        λ_s, grasp margin P_stab.
    switching : float
        λ_c, action switching P_chg.
    """

    pose: float = 1.0
    magnitude: float = 0.05
    limit: float = 50.0
    stability: float = 10.0
    switching: float = 0.1

    def __post_init__(self) -> None:
        for f in fields(self):
            object.__setattr__(self, f.name, _number(f"weights.{f.name}", getattr(self, f.name), nonneg=True))


@dataclass(frozen=True, eq=False)
class Task:
    """The pose-adjustment task: start, stop rule and pose-error metric.

    Parameters
    ----------
    initial_pose : array_like, shape (D,)
        s₀, degrees.
    threshold : float
        Success when ``‖s_d − s_k‖₂ < threshold`` (degrees, > 0).
    max_steps : int
        Failure when this many actions were executed without success.
    Q : array_like, shape (D, D), optional
        Pose-error weight, symmetric positive semi-definite; default identity.
    target : array_like, shape (D,), optional
        A default target s_d; episodes may be given another.
    """

    initial_pose: np.ndarray
    threshold: float = 1.0
    max_steps: int = 50
    Q: np.ndarray | None = None
    target: np.ndarray | None = None

    @classmethod
    def default_threshold(cls, n_axes: int) -> float:
        """The paper's stop threshold for D pose axes: the field default (1.0°) for one, 1.5° for more."""
        return cls.threshold if n_axes == 1 else 1.5

    @classmethod
    def default_initial_pose(cls, n_axes: int) -> np.ndarray:
        """The default start pose s₀ of D pose axes: zero, shape (D,)."""
        return np.zeros(n_axes)

    def __post_init__(self) -> None:
        s0 = _array("task.initial_pose", self.initial_pose, 1)
        d = s0.shape[0]
        object.__setattr__(self, "initial_pose", s0)
        object.__setattr__(self, "threshold", _number("task.threshold", self.threshold, positive=True))
        object.__setattr__(self, "max_steps", _number("task.max_steps", self.max_steps, integer=True, lo=0, hi=MAX_STEPS))
        Q = np.eye(d) if self.Q is None else _array("task.Q", self.Q, 2)
        if Q.shape != (d, d):
            raise ConfigError("task.Q", _tolist(self.Q), f"must be {d}x{d}, one row per pose axis")
        if not np.allclose(Q, Q.T):
            raise ConfigError("task.Q", _tolist(self.Q), "must be symmetric")
        if np.min(np.linalg.eigvalsh(Q)) < -1e-12:
            raise ConfigError("task.Q", _tolist(self.Q), "must be positive semi-definite")
        Q = np.array(Q)
        Q.setflags(write=False)
        object.__setattr__(self, "Q", Q)
        if self.target is not None:
            object.__setattr__(self, "target", check_pose("task.target", self.target, d))


@dataclass(frozen=True)
class PlantSpec:
    """Which plant runs the closed loop and its options.

    Attributes
    ----------
    kind : str
        ``"table"`` for the paper's stochastic table plant (eq. 3).
    effect_error : float
        Maximum proportional action-effect error; ρ_k ~ U(−e, e).
    noise_sd : float
        Standard deviation ξ of the per-step pose noise, degrees (for a
        physics plant: the observation noise).
    options : dict
        Back-end specific options (the ``[plant.options]`` table), validated
        by the back-end that reads them.
    """

    kind: str = "table"
    effect_error: float = 0.1
    noise_sd: float = 0.1
    options: dict = field(default_factory=dict, compare=False, hash=False)

    def __post_init__(self) -> None:
        _choice("plant.kind", self.kind)  # the kinds are registered by postgrasp.plants
        object.__setattr__(self, "effect_error", _number("plant.effect_error", self.effect_error, nonneg=True))
        object.__setattr__(self, "noise_sd", _number("plant.noise_sd", self.noise_sd, nonneg=True))
        if not isinstance(self.options, dict):
            raise ConfigError("plant.options", self.options, "must be a table")
        object.__setattr__(self, "options", dict(self.options))


@dataclass(frozen=True, eq=False)
class Config:
    """A complete problem: everything a planner and a plant need.

    Construct from a preset (:func:`postgrasp.paper_config`) or a TOML file
    (:func:`postgrasp.io.load_config`); change parts with :meth:`replace`.
    """

    actions: ActionSet
    effects: EffectTable
    motors: MotorRange
    weights: CostWeights
    task: Task
    grasp: GraspFloor = field(default_factory=GraspFloor)
    horizon: int = 3
    search: str = "auto"
    plant: PlantSpec = field(default_factory=PlantSpec)
    online: OnlineSpec = field(default_factory=OnlineSpec)
    name: str = "custom"

    def __post_init__(self) -> None:
        object.__setattr__(self, "horizon", _number("planner.horizon", self.horizon, integer=True, lo=1, hi=MAX_HORIZON))
        _choice("planner.search", self.search)  # the methods are registered by postgrasp.search.registry
        A, M = self.actions.sigma.shape
        if self.effects.n_actions != A:
            raise ConfigError(
                "effects.mu",
                _tolist(self.effects.mu),
                f"must have {A} rows, one per action in actions.sigma (got {self.effects.n_actions})",
            )
        if self.effects.jacobian is not None and self.effects.jacobian.shape[2] != M:
            raise ConfigError(
                "effects.jacobian",
                _tolist(self.effects.jacobian),
                f"must have {M} columns per matrix, one per motor",
            )
        if self.motors.initial.shape[0] != M:
            raise ConfigError(
                "motors.initial",
                _tolist(self.motors.initial),
                f"must have {M} entries, one per column of actions.sigma",
            )
        if self.task.initial_pose.shape[0] != self.effects.n_axes:
            raise ConfigError(
                "task.initial_pose",
                _tolist(self.task.initial_pose),
                f"must have {self.effects.n_axes} entries, one per column of effects.mu",
            )
        for j in self.grasp.support:
            if j >= M:
                raise ConfigError("grasp.support", list(self.grasp.support), f"motor index {j} is not below {M}")
        if self.grasp.predictive and self.grasp.margin_effect.shape[0] != A:
            raise ConfigError(
                "grasp.margin_effect",
                _tolist(self.grasp.margin_effect),
                f"must have {A} rows, one per action (got {self.grasp.margin_effect.shape[0]})",
            )
        if self.grasp.state_dependent and self.grasp.margin_anchors.shape[1] != M:
            raise ConfigError("grasp.margin_anchors", _tolist(self.grasp.margin_anchors),
                              f"must have {M} columns, one per motor (got {self.grasp.margin_anchors.shape[1]})")
        if self.online.prior_cov is not None:
            n = self.online.prior_cov.shape[0]
            # The motor-linear model's parameters: μ and the slopes of the motors some action moves.
            F = A * (1 + int(np.any(self.actions.sigma != 0, axis=0).sum()))
            linear = self.online.model == "motor_linear" or (self.online.model == "auto" and not self.effects.constant)
            if n != A and not (linear and n == F):
                raise ConfigError("online.prior_cov", list(self.online.prior_cov.shape),
                                  f"must be ({A}, {A}), one row and column per action"
                                  + (f", or ({F}, {F}) for the motor-linear model" if linear else ""))

    @property
    def n_axes(self) -> int:
        """Pose dimension D."""
        return self.effects.n_axes

    def replace(self, **changes: object) -> "Config":
        """A copy with some fields replaced (validated again)."""
        return replace(self, **changes)  # type: ignore[arg-type]

    def at_margin(self, nu: np.ndarray) -> "Config":
        """This config with the constant margin model ``nu`` (A, K) (:meth:`GraspFloor.at`): one decision's."""
        out = object.__new__(Config)
        out.__dict__.update(self.__dict__)
        object.__setattr__(out, "grasp", self.grasp.at(nu))
        return out

    def with_effects(self, effects: "EffectTable") -> "Config":
        """A copy with another effect table of the same shape and kind (online learning, every step).

        Only the table is checked (its shape and axes against this one's): the
        rest was validated when this config was made, and is shared.
        """
        if not isinstance(effects, EffectTable):
            raise ConfigError("effects", type(effects).__name__, "must be an EffectTable")
        if effects.mu.shape != self.effects.mu.shape or effects.axes != self.effects.axes or (
                effects.constant != self.effects.constant):
            return self.replace(effects=effects)  # a different shape: the full check names what is wrong
        out = object.__new__(Config)
        out.__dict__.update(self.__dict__)
        object.__setattr__(out, "effects", effects)
        return out
