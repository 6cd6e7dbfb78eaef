"""Online learning of the action-effect table (the paper's future work).

A learner holds a model of the table μ (A, D). The closed loop tells it every
executed step (the action, the motor references it started from, the observed
pose change) and asks it, before the next decision, for the table to plan on
(:meth:`EffectModel.table`). The planner then runs its exact search over that
table, unchanged: learning never makes a decision inexact.

Learners (``[online] method``, ``simulate --online METHOD``):

``median``
    :class:`OnlineEffectTable`: per action, the median of its last observed
    changes. An action the planner never chooses is never corrected.
``bayes``
    A Gaussian model of the table (:class:`StructuredMixture` of :class:`JointGaussian`
    hypotheses, below), planning on the posterior mean.
``thompson``
    The Gaussian model, planning on one posterior sample per decision
    (Thompson sampling): it explores where the model is uncertain, in
    proportion to that uncertainty.
``optimistic``
    The Gaussian model, planning on the posterior mean with each action's
    predicted change moved towards the target by ``optimism`` of its posterior
    standard deviations (optimism in the face of uncertainty, aimed at the
    goal): an untried action that might help is tried, a known one is rated
    by its mean. It needs the decision's pose error, which the loop passes to
    :meth:`EffectModel.table`.

The joint model
---------------
vec(μ) is Gaussian with covariance ``P ⊗ I_D``: the D pose axes share one
(A, A) covariance ``P`` over the actions and have their own means. The prior
mean is the starting table μ₀; the prior covariance is a sum of three
structures, each with its own scale (``[online]`` keys)::

    P₀ = τ_T² μ₀μ₀ᵀ + τ_J² σσᵀ + τ_r² diag(σ_a ≠ 0)

- ``transform_sd`` τ_T: a pose-plane transform, μ = μ₀Tᵀ with T's entries
  ~ N(I, τ_T²): a mirrored or rotated camera, a scaled effect. One observed
  action informs every action whose prior effect is not orthogonal to it.
- ``jacobian_sd`` τ_J: a motor Jacobian, μ_a = J σ_a with J's entries
  ~ N(0, τ_J²) (Δs ≈ J·δσ_a, δ absorbed in J): every executed step informs
  every action that moves the same motors.
- ``residual_sd`` τ_r: per-action residuals, for effects not linear in σ.

The zero action keeps a zero effect. An observed change y of action a is
``μ_a + ε``, ε ~ N(0, r I), ``r = noise_sd²``; the Kalman update is exact and
costs O(A²·D). ``forget`` adds ``forget·P₀`` to ``P`` before each update (a
slowly drifting truth); an observation whose normalised innovation
‖y − m_a‖²/(D (P_aa + r)) exceeds ``surprise`` adds ``P₀`` back (a sudden
change: trust the data again). ``explore`` scales the Thompson sample's
deviation from the mean (1 = a full posterior sample). ``prior_cov`` replaces
P₀ (e.g. the posterior of an earlier run, written by ``--save-model``).

The hypotheses' mixture
-----------------------
The joint model's prior is broad because it has to cover every way a table can be
wrong, so it learns one action at a time. The common ways are low-dimensional, and a
step that fits one of them says far more about the untried actions. ``[online]
structures`` (default ``("joint", "transform", "linear")``) mixes the joint model with
such hypotheses, each a joint Gaussian (:class:`JointGaussian`, same noise, forgetting
and surprise) with a few parameters and per-action residuals of sd ε = ``structure_sd``
(0.15°):

- ``transform``: μ = μ₀Tᵀ, T ~ N(I, τ_T²) entrywise: P₀ = τ_T² μ₀μ₀ᵀ + ε² I (a camera
  mounted otherwise, the table rotated or scaled in the pose plane; 4 numbers in 2-D).
- ``linear``: the effect is linear in the motor increment, μ = σJ, with J around the
  prior table's least-squares motor-linear part J₀ = argmin ‖σJ − μ₀‖: prior mean σJ₀,
  P₀ = τ_J² σσᵀ + ε² I (a physical hand to first order; D·M numbers, the motors' columns
  of J: one step of each motor direction determines the whole table).

:class:`StructuredMixture` updates every hypothesis with every step and weighs them by
their evidence ∏ N(y_k; m_{a_k}, S_k I) (equal prior weights): a hypothesis that keeps
predicting the steps takes the weight, and its sharp predictions correct the untried
actions at once. The estimate is the mixture's mean and covariance (the weighted
covariances plus the spread of the means); until the estimate first misses an observed
change (by more than 3 noise sds) it is the joint hypothesis alone, so a correct table is
planned on exactly as by the joint model. ``structures = ["joint"]`` is the joint model
alone. A ``prior_cov`` (a warm start, an earlier run's posterior, or a calibration's
``--online-prior``) is the joint hypothesis's prior; the other hypotheses keep their
structured priors, so a table trusted tightly still recovers when it turns out mirrored or
drifted.

Seeding follows Gymnasium's contract: ``reset(seed=s)`` re-seeds and restarts
from the prior, ``reset()`` restarts and continues the stream.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

from .errors import ConfigError
from .validation import bounded, number

__all__ = [
    "EffectModel", "OnlineEffectTable", "JointGaussian", "StructuredMixture", "MotorLinearGaussian", "OnlineSpec",
    "LEARNERS", "MODELS", "STRUCTURES",
    "make_learner", "learner_seed",
]

#: ``optimistic`` turns its optimism on once the mean has missed an observed change by more than this
#: many noise standard deviations (a correct table does so with probability e^(−MISSED²/2·D/2)...).
_MISSED = 3.0

#: Spawn-key word that separates a learner's random stream from the plant's stream of the same seed.
_LEARNER_STREAM = 0x1EA5

#: The values of ``[online] method``; "off" plans on the config's table.
LEARNERS = ("off", "median", "bayes", "thompson", "optimistic")

#: The values of ``[online] model``: what the Gaussian learners learn (see :class:`OnlineSpec`).
MODELS = ("auto", "table", "motor_linear")

#: The hypotheses of the Gaussian learners' mixture (``[online] structures``; see the module docstring).
STRUCTURES = ("joint", "transform", "linear")


@dataclass(frozen=True, eq=False)
class OnlineSpec:
    """How the effect table is learned online: the ``[online]`` section of a config.

    Attributes
    ----------
    method : str
        One of :data:`LEARNERS`.
    transform_sd, jacobian_sd, residual_sd : float
        Prior scales of the joint model (τ_T, τ_J, τ_r; see the module docstring).
    noise_sd : float
        Standard deviation of an observed pose change around its mean, degrees.
    forget : float
        Fraction of the prior covariance added before each update (drift), >= 0.
    surprise : float
        Normalised innovation above which the prior covariance is added back.
    explore : float
        Scale of the Thompson sample's deviation from the mean, >= 0.
    optimism : float
        ``optimistic``: each action's predicted change is moved towards the target by this many
        of its posterior standard deviations, >= 0.
    structures : tuple of str
        The hypotheses of the Gaussian learners' mixture (:data:`STRUCTURES`); must include
        ``"joint"``. ``("joint",)`` is the single joint Gaussian.
    structure_sd : float
        Per-action residual sd of the low-dimensional hypotheses (``transform``, ``linear``), > 0.
    model : str
        What the Gaussian learners learn (:data:`MODELS`): ``"table"``, a constant table; ``"motor_linear"``,
        a state-dependent one, μ_a(m) = μ_a + J_a (m − m_ref) (:class:`MotorLinearGaussian`); ``"auto"``
        (default), the kind of the config's table (``motor_linear`` when ``[effects] jacobian`` is given).
    gradient_sd : float
        ``motor_linear``: the prior scale τ_G of the slopes J (degrees of pose change per degree of
        reference), >= 0.
    window, min_samples : int
        The median learner's window and the samples it needs before replacing a row.
    prior_cov : ndarray, shape (A, A), optional
        Replaces the structured prior covariance P₀; must be symmetric positive definite
        (an action known to have no effect may have a zero row and column).
    """

    method: str = "off"
    transform_sd: float = 1.0
    jacobian_sd: float = 1.0
    residual_sd: float = 0.5
    noise_sd: float = 0.15
    forget: float = 0.0
    surprise: float = 12.0
    explore: float = 0.3
    optimism: float = 0.6
    structures: tuple = STRUCTURES
    structure_sd: float = 0.15
    model: str = "auto"
    gradient_sd: float = 0.01
    window: int = 9
    min_samples: int = 3
    prior_cov: Any = None

    def __post_init__(self) -> None:
        if not isinstance(self.method, str) or self.method not in LEARNERS:
            raise ConfigError("online.method", self.method, f"must be one of {', '.join(LEARNERS)}")
        if not isinstance(self.model, str) or self.model not in MODELS:
            raise ConfigError("online.model", self.model, f"must be one of {', '.join(MODELS)}")
        for f in fields(self):
            if f.name in ("method", "prior_cov", "structures", "model"):
                continue
            integer = f.name in ("window", "min_samples")
            lo = 1 if integer else None
            positive = f.name in ("noise_sd", "surprise", "structure_sd")
            v = number(f"online.{f.name}", getattr(self, f.name), integer=integer, lo=lo, positive=positive,
                       nonneg=not positive)
            object.__setattr__(self, f.name, v)
        if self.min_samples > self.window:
            raise ConfigError("online.min_samples", self.min_samples, f"must be in 1..{self.window} (online.window)")
        if self.prior_cov is not None:
            object.__setattr__(self, "prior_cov", _spd("online.prior_cov", self.prior_cov))
        object.__setattr__(self, "structures", _structures(self.structures))

    @property
    def enabled(self) -> bool:
        return self.method != "off"


def _structures(value) -> tuple:
    """A tuple of distinct :data:`STRUCTURES` names that includes "joint", or a ConfigError."""
    name = "online.structures"
    if isinstance(value, str) or not isinstance(value, (list, tuple)) or not all(isinstance(v, str) for v in value):
        raise ConfigError(name, value, f"must be a list of names out of {', '.join(STRUCTURES)}")
    out = tuple(value)
    bad = [v for v in out if v not in STRUCTURES]
    if bad:
        raise ConfigError(name, list(out), f"unknown structure {bad[0]!r} (known: {', '.join(STRUCTURES)})")
    if len(set(out)) != len(out):
        raise ConfigError(name, list(out), "names a structure twice")
    if "joint" not in out:
        raise ConfigError(name, list(out), 'must include "joint" (the model until the table first misses)')
    return out


def _spd(name: str, value) -> np.ndarray:
    """A symmetric positive-definite matrix, or a ConfigError naming ``name``."""
    try:
        P = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(name, value, "must be a square matrix of numbers") from None
    if P.ndim != 2 or P.shape[0] != P.shape[1] or not bounded(P):
        raise ConfigError(name, np.asarray(value, dtype=object).tolist(), "must be a finite square matrix")
    if not np.allclose(P, P.T, rtol=1e-9, atol=1e-12):
        raise ConfigError(name, "...", "must be symmetric")
    # The zero action's row and column may be exactly zero (its effect is known to be zero);
    # the rest must be positive definite.
    moving = np.any(P != 0.0, axis=1)
    try:
        np.linalg.cholesky(P[np.ix_(moving, moving)])
    except np.linalg.LinAlgError:
        raise ConfigError(name, "...", "must be positive definite (zero rows and columns allowed)") from None
    return P


class EffectModel:
    """The interface the closed loop uses: ``reset``, ``observe``, ``table``.

    Subclasses also give the current estimate (:meth:`mean`, :meth:`sd`) and a
    JSON-safe :meth:`state` for the log.
    """

    name = ""

    def reset(self, seed=None) -> None:
        """Start from the prior again (a new episode); ``seed`` re-seeds any sampling."""
        raise NotImplementedError

    def observe(self, action: int, motors, change) -> None:
        """Record one executed step: ``action`` from references ``motors`` (M,) changed the pose by ``change`` (D,)."""
        raise NotImplementedError

    def table(self, error=None, motors=None):
        """The table to plan the next decision on: an (A, D) array, or an EffectTable (a state-dependent model).

        ``error`` (D,), when the loop knows it, is that decision's pose error s_d − s_k: a
        learner that aims its exploration at the target uses it; ``motors`` (M,), the decision's
        references, a state-dependent learner evaluates its uncertainty at; the others ignore them.
        """
        return self.mean()

    def mean(self) -> np.ndarray:
        """The current estimate of the table, shape (A, D)."""
        raise NotImplementedError

    def sd(self) -> np.ndarray:
        """Its standard deviation per entry, shape (A, D) (NaN where the learner has none)."""
        raise NotImplementedError

    def state(self) -> dict:
        """The model state for the log: method, mean and sd (NaN: none)."""
        return {"method": self.name, "mean": self.mean(), "sd": self.sd()}

    def learned_config(self, cfg):
        """``cfg`` with the learned table as its effect table, to start the next run warm.

        A model with a covariance also writes it as ``online.prior_cov``, so
        the next run starts from this posterior, not from the structured prior.
        """
        effects = type(cfg.effects)(self.mean(), axes=cfg.effects.axes)
        online = cfg.online if self.name == cfg.online.method else replace(cfg.online, method=self.name)
        return cfg.replace(effects=effects, online=online)


class OnlineEffectTable(EffectModel):
    """The effect table updated per action from the steps observed in closed loop.

    Each action keeps the last ``window`` observed pose changes; its row is
    their median once at least ``min_samples`` are in, and the prior row
    before that.

    Parameters
    ----------
    prior : array_like, shape (A, D)
        The starting table (e.g. a calibrated one).
    window : int
    min_samples : int
    """

    name = "median"

    def __init__(self, prior, window: int = 9, min_samples: int = 3):
        self.prior = np.array(prior, dtype=float)
        if self.prior.ndim != 2:
            raise ConfigError("prior", self.prior.tolist(), "must be an (A, D) table")
        if window < 1:
            raise ConfigError("window", window, "must be >= 1")
        if not 1 <= min_samples <= window:
            raise ConfigError("min_samples", min_samples, f"must be in 1..{window}")
        self.window, self.min_samples = int(window), int(min_samples)
        self.reset()

    def reset(self, seed=None) -> None:
        self._buf: list[list[np.ndarray]] = [[] for _ in range(self.prior.shape[0])]

    def observe(self, action: int, motors, change) -> None:
        self.update(action, change)

    def update(self, action: int, change) -> None:
        """Record one observed pose change of ``action``."""
        buf = self._buf[int(action)]
        buf.append(np.asarray(change, dtype=float).reshape(self.prior.shape[1]))
        if len(buf) > self.window:
            buf.pop(0)

    def mean(self) -> np.ndarray:
        out = self.prior.copy()
        for a, buf in enumerate(self._buf):
            if len(buf) >= self.min_samples:
                out[a] = np.median(np.array(buf), axis=0)
        return out

    @property
    def mu(self) -> np.ndarray:
        """The current table, shape (A, D)."""
        return self.mean()

    def sd(self) -> np.ndarray:
        return np.full(self.prior.shape, np.nan)

    def counts(self) -> np.ndarray:
        """Samples held per action."""
        return np.array([len(b) for b in self._buf])


class _Gaussian(EffectModel):
    """What the Gaussian learners share: the state (mean :attr:`m`, covariance :attr:`P`), its reset,
    the Kalman step with forgetting and surprise, and a posterior sample.

    A subclass sets ``prior`` (its mean's shape), ``spec``, ``_seed`` and calls :meth:`_use_prior_cov`.
    """

    def _use_prior_cov(self, P0) -> None:
        self.P0 = P0
        self._moving = np.flatnonzero(np.any(P0 != 0.0, axis=1))  # parameters the prior lets move
        self._block = np.ix_(self._moving, self._moving)
        self._jitter_eye = 1e-12 * max(1.0, float(np.trace(P0))) * np.eye(self._moving.size)
        self.noise_var = self.spec.noise_sd**2

    def reset(self, seed=None) -> None:
        if seed is not None or not hasattr(self, "rng"):
            self.rng = np.random.default_rng(seed if seed is not None else self._seed)
        self.m = self.prior.copy()
        self.P = self.P0.copy()
        self.surprises = 0
        self.missed = 0
        self.log_evidence = 0.0

    def _kalman(self, y: np.ndarray, predicted: np.ndarray, gain_of) -> None:
        """The exact update from ``y`` (D,), the observed value of the prediction ``predicted``.

        ``gain_of(P)`` -> (P φ, φᵀ P, φᵀ P φ) for the step's features φ (the parameters' weights in
        the prediction). Forgetting first adds ``forget`` P₀; a very surprising step adds P₀ again.
        """
        P = self.P
        if self.spec.forget:
            P = P + self.spec.forget * self.P0
        innov = y - predicted
        n2 = float(innov @ innov)
        if n2 > _MISSED**2 * y.shape[0] * self.noise_var:
            self.missed += 1  # the mean missed by more than the noise explains: the table is wrong
        col, row, s = gain_of(P)
        S = s + self.noise_var
        if n2 / (S * y.shape[0]) > self.spec.surprise:
            P = P + self.P0  # a very surprising step: trust the data again
            col, row, s = gain_of(P)
            S = s + self.noise_var
            self.surprises += 1
        # log N(y; prediction, S I): the evidence StructuredMixture weighs its hypotheses by
        self.log_evidence = -0.5 * (n2 / S + y.shape[0] * np.log(2.0 * np.pi * S))
        gain = col / S
        self.m = self.m + np.outer(gain, innov)
        P = P - np.outer(gain, row)
        self.P = 0.5 * (P + P.T)

    def _sample(self, mean: np.ndarray) -> np.ndarray:
        """``mean`` plus ``explore`` times a draw of N(0, P) per axis (parameters P holds at zero stay put)."""
        z = self.rng.standard_normal(mean.shape)
        idx = self._moving
        P = self.P[self._block]
        try:
            L = np.linalg.cholesky(P + self._jitter_eye)
        except np.linalg.LinAlgError:  # numerically semi-definite: the symmetric square root
            w, V = np.linalg.eigh(P)
            L = V * np.sqrt(np.clip(w, 0.0, None))
        out = mean.copy()
        out[idx] += self.spec.explore * (L @ z[idx])
        return out


class JointGaussian(_Gaussian):
    """A Gaussian model of the whole table, learned from every step (see the module docstring).

    Parameters
    ----------
    prior : array_like, shape (A, D)
        The prior mean μ₀.
    sigma : array_like, shape (A, M)
        The action set's normalised increments σ.
    spec : OnlineSpec, optional
        Prior scales, noise, forgetting, surprise, exploration (default: :class:`OnlineSpec`).
    thompson : bool
        Plan on a posterior sample (True) or on the mean (False).
    optimistic : bool
        Plan on the mean made optimistic towards the target (needs ``thompson=False``).
    seed : int, SeedSequence, Generator or None
    cov : array_like, shape (A, A), optional
        The prior covariance, replacing both the structured P₀ and ``spec.prior_cov``
        (:class:`StructuredMixture` builds its hypotheses with it).
    """

    def __init__(self, prior, sigma, spec: OnlineSpec | None = None, *, thompson: bool = True,
                 optimistic: bool = False, seed=None, cov=None):
        self.prior = np.array(prior, dtype=float)
        sigma = np.asarray(sigma, dtype=float)
        if self.prior.ndim != 2 or sigma.ndim != 2 or sigma.shape[0] != self.prior.shape[0]:
            raise ConfigError("prior", list(self.prior.shape), f"must be an (A, D) table with A = {sigma.shape[0]}")
        self.spec = spec = OnlineSpec() if spec is None else spec
        if thompson and optimistic:
            raise ConfigError("online.method", "thompson+optimistic", "a learner samples or is optimistic, not both")
        self.name = "thompson" if thompson else ("optimistic" if optimistic else "bayes")
        self.thompson = bool(thompson)
        self.optimistic = bool(optimistic)
        moves = np.any(sigma != 0, axis=1) | np.any(self.prior != 0, axis=1)
        if cov is not None:  # a hypothesis of StructuredMixture: its own prior covariance
            P0 = np.array(cov, dtype=float)
        elif spec.prior_cov is not None:
            if spec.prior_cov.shape != (sigma.shape[0],) * 2:
                raise ConfigError("online.prior_cov", list(spec.prior_cov.shape),
                                  f"must be ({sigma.shape[0]}, {sigma.shape[0]}), one row and column per action")
            P0 = spec.prior_cov.copy()
        else:
            P0 = (spec.transform_sd**2 * (self.prior @ self.prior.T) + spec.jacobian_sd**2 * (sigma @ sigma.T)
                  + spec.residual_sd**2 * np.diag(moves.astype(float)))
        self._use_prior_cov(P0)
        self._seed = seed
        self.reset(seed)

    def observe(self, action: int, motors, change) -> None:
        a = int(action)
        y = np.asarray(change, dtype=float).reshape(self.m.shape[1])
        self._kalman(y, self.m[a], lambda P: (P[:, a], P[a], P[a, a]))  # φ = e_a: action a's row

    def mean(self) -> np.ndarray:
        return self.m.copy()

    def sd(self) -> np.ndarray:
        s = np.sqrt(np.clip(np.diag(self.P), 0.0, None))
        return np.repeat(s[:, None], self.m.shape[1], axis=1)

    def table(self, error=None, motors=None) -> np.ndarray:
        if self.optimistic:
            return self._optimistic(error)
        if not self.thompson or self.spec.explore == 0.0:
            return self.mean()
        return self._sample(self.m)  # the zero action's row and column stay exactly zero

    def _optimistic(self, error) -> np.ndarray:
        """The mean, each action's change moved towards the target by ``optimism`` posterior sds.

        Optimism in the face of uncertainty, aimed at the goal: an action the model knows little
        about is rated as if it might make progress, so the planner tries it, and once tried its
        sd (and the optimism) shrinks; a well-known action is rated by its mean.
        """
        out = self.mean()
        if error is None or self.spec.optimism == 0.0 or not self.missed:
            return out
        e = np.asarray(error, dtype=float).reshape(out.shape[1])
        n = float(np.sqrt(e @ e))
        if n == 0.0:
            return out
        sd = np.sqrt(np.clip(np.diag(self.P), 0.0, None))  # the zero action's is 0: it stays exactly zero
        return out + self.spec.optimism * np.outer(sd, e / n)

    def state(self) -> dict:
        return {**super().state(), "cov": self.P, "surprises": self.surprises}

    def learned_config(self, cfg):
        out = super().learned_config(cfg)
        return out.replace(online=replace(out.online, prior_cov=self.P.copy()))


class StructuredMixture(EffectModel):
    """A mixture of joint Gaussians, one per hypothesis of the table's structure (see the module docstring).

    Each hypothesis is a :class:`JointGaussian` with its own prior mean and covariance, updated by
    every step (with its own forgetting and surprise); its weight is its prior weight (equal)
    times the evidence of the steps it has seen, ∏ N(y_k; m_{a_k}, S_k I). Until the estimate
    first misses an observed change by more than 3 noise sds the learner is the ``joint``
    hypothesis alone (a table that keeps predicting right is planned on as the joint model
    does); from then on the estimate is the mixture's mean, its covariance the mixture's (the
    weighted covariances plus the spread of the means), and ``optimistic`` leans each action by
    ``optimism`` of that sd, ``thompson`` samples a hypothesis by weight, then a table from it.

    Parameters
    ----------
    prior, sigma, spec, thompson, optimistic, seed
        As :class:`JointGaussian`.
    """

    def __init__(self, prior, sigma, spec: OnlineSpec | None = None, *, thompson: bool = True,
                 optimistic: bool = False, seed=None):
        self.spec = spec = OnlineSpec() if spec is None else spec
        joint = JointGaussian(prior, sigma, spec, thompson=thompson, optimistic=optimistic, seed=seed)
        self.name, self.thompson, self.optimistic = joint.name, joint.thompson, joint.optimistic
        self.prior = joint.prior
        sigma = np.asarray(sigma, dtype=float)
        mu0 = joint.prior
        moves = np.diag((np.any(sigma != 0, axis=1) | np.any(mu0 != 0, axis=1)).astype(float))
        eps2 = spec.structure_sd**2
        self.parts: list[JointGaussian] = []
        for name in spec.structures:
            if name == "joint":
                self.parts.append(joint)
                continue
            if name == "transform":  # μ = μ₀Tᵀ: a camera mounted otherwise, a scaled effect
                mean, cov = mu0, spec.transform_sd**2 * (mu0 @ mu0.T) + eps2 * moves
            else:  # "linear": μ = σJ around the prior's motor-linear part σJ₀
                J0 = np.linalg.lstsq(sigma, mu0, rcond=None)[0]
                mean, cov = sigma @ J0, spec.jacobian_sd**2 * (sigma @ sigma.T) + eps2 * moves
            self.parts.append(JointGaussian(mean, sigma, spec, thompson=thompson, optimistic=optimistic, cov=cov))
        self.joint = joint
        self.noise_var = spec.noise_sd**2
        self._seed = seed
        self.reset(seed)

    def reset(self, seed=None) -> None:
        self.joint.reset(seed)
        self.rng = self.joint.rng
        for part in self.parts:
            if part is not self.joint:
                part.reset()
                part.rng = self.rng  # one stream for the learner
        self.log_weights = np.zeros(len(self.parts))  # equal prior weights
        self.missed = 0
        self._moments = None  # (weights, mean, covariance) of the mixture, computed once per update

    @property
    def surprises(self) -> int:
        return self.joint.surprises

    @property
    def P0(self) -> np.ndarray:
        """The joint hypothesis's prior covariance (``spec.prior_cov`` when given)."""
        return self.joint.P0

    @property
    def weights(self) -> np.ndarray:
        """The hypotheses' posterior weights, in ``spec.structures`` order."""
        return self._mix()[0].copy()

    def _mix(self):
        """(weights, mean, per-action variance = diag of :attr:`P`), computed once per update."""
        if self._moments is None:
            w = np.exp(self.log_weights - self.log_weights.max())
            w /= w.sum()
            ms = np.array([p.m for p in self.parts])  # (K, A, D)
            m = np.tensordot(w, ms, axes=1)
            d = ms - m
            spread = (d * d).sum(axis=2) / m.shape[1]  # (K, A)
            var = w @ (np.array([p.P.diagonal() for p in self.parts]) + spread)
            self._moments = (w, m, np.clip(var, 0.0, None))
        return self._moments

    @property
    def mixed(self) -> bool:
        """Is the estimate the mixture's (the table has missed), not the joint hypothesis's alone?"""
        return self.missed > 0

    def observe(self, action: int, motors, change) -> None:
        a = int(action)
        y = np.asarray(change, dtype=float).reshape(self.prior.shape[1])
        innov = y - self.mean()[a]
        if float(innov @ innov) > _MISSED**2 * y.shape[0] * self.noise_var:
            self.missed += 1
        for k, part in enumerate(self.parts):
            part.observe(a, motors, y)
            self.log_weights[k] += part.log_evidence
        self._moments = None

    def mean(self) -> np.ndarray:
        if not self.mixed:
            return self.joint.mean()
        return self._mix()[1].copy()

    @property
    def P(self) -> np.ndarray:
        """The (A, A) covariance shared by the axes: Σ w_k (P_k + (m_k − m)(m_k − m)ᵀ / D)."""
        if not self.mixed:
            return self.joint.P.copy()
        w, m, _ = self._mix()
        D = m.shape[1]
        P = sum(wk * (p.P + (p.m - m) @ (p.m - m).T / D) for wk, p in zip(w, self.parts))
        return 0.5 * (P + P.T)

    def sd(self) -> np.ndarray:
        if not self.mixed:
            return self.joint.sd()
        s = np.sqrt(self._mix()[2])
        return np.repeat(s[:, None], self.prior.shape[1], axis=1)

    def table(self, error=None, motors=None) -> np.ndarray:
        if not self.mixed:
            return self.joint.table(error)
        if self.optimistic:
            _, out, var = self._mix()
            out = out.copy()
            if error is None or self.spec.optimism == 0.0:
                return out
            e = np.asarray(error, dtype=float).reshape(out.shape[1])
            n = float(np.sqrt(e @ e))
            if n == 0.0:
                return out
            return out + self.spec.optimism * np.outer(np.sqrt(var), e / n)
        if not self.thompson or self.spec.explore == 0.0:
            return self.mean()
        k = int(self.rng.choice(len(self.parts), p=self._mix()[0]))
        return self.parts[k].table(error)

    def state(self) -> dict:
        return {**super().state(), "cov": self.P, "surprises": self.surprises,
                "weights": dict(zip(self.spec.structures, self.weights.tolist()))}

    def learned_config(self, cfg):
        """As :meth:`JointGaussian.learned_config`: the mixture's mean and covariance (a warm start's joint prior)."""
        out = super().learned_config(cfg)
        return out.replace(online=replace(out.online, prior_cov=self.P))


class MotorLinearGaussian(_Gaussian):
    """A Gaussian model of a state-dependent table, learned from every step (``[online] model = "motor_linear"``).

    The effect of action a from references m is μ_a(m) = μ_a + J_a (m − m_ref), the model of
    ``[effects] jacobian`` (a calibration's ``--jacobian`` fit). For each pose axis the parameters
    θ = (μ_1 … μ_A, J_1[:, moved] … J_A[:, moved]) (F = A (1 + M') numbers, M' the motors some action
    moves; :attr:`m`, (F, D)) share one (F, F) covariance Σ (:attr:`P`; Σ ⊗ I_D, as the joint model's P); a step of action a from m
    observes φᵀθ + ε with φ = (e_a, e_a ⊗ (m − m_ref)), ε ~ N(0, r), and the Kalman update is exact,
    O(F·M').

    Prior: the mean is the config's table (its μ and J when it has ``jacobian``, else J = 0 around
    m_ref = ``motors.initial``); the covariance is block-diagonal, the joint model's P₀ for μ and
    τ_G² (σσᵀ + diag(moves)) ⊗ I_M' for the slopes (τ_G = ``gradient_sd``): the slope of action a in
    motor j is G_j σ_a plus its own, so a slope seen on one action informs every action that moves the
    same motors, as the joint model's Jacobian term does for μ. Forgetting, surprise, ``thompson``
    (a posterior sample of θ) and ``optimistic`` (each action's change at the decision's references
    moved towards the target by ``optimism`` of its predictive sd, once the mean has missed) are the
    joint model's. :meth:`table` is an :class:`~postgrasp.problem.EffectTable` with ``jacobian``: the
    search plans on the state-dependent model exactly, action by action along each sequence.

    Parameters
    ----------
    prior : EffectTable
        The starting table (constant or motor-linear).
    sigma : array_like, shape (A, M)
    reference : array_like, shape (M,)
        m_ref for a constant prior (ignored when ``prior`` has a jacobian: its own reference).
    spec, thompson, optimistic, seed
        As :class:`JointGaussian`. ``spec.prior_cov`` of shape (F, F) (an earlier run's posterior)
        replaces Σ₀; of shape (A, A) it replaces P₀, the μ block.
    """

    def __init__(self, prior, sigma, reference, spec: OnlineSpec | None = None, *, thompson: bool = True,
                 optimistic: bool = False, seed=None):
        from .problem import EffectTable

        if not isinstance(prior, EffectTable):
            prior = EffectTable(prior)
        self.spec = spec = OnlineSpec() if spec is None else spec
        if thompson and optimistic:
            raise ConfigError("online.method", "thompson+optimistic", "a learner samples or is optimistic, not both")
        self.name = "thompson" if thompson else ("optimistic" if optimistic else "bayes")
        self.thompson, self.optimistic = bool(thompson), bool(optimistic)
        self.axes = prior.axes
        sigma = np.asarray(sigma, dtype=float)
        A, D = prior.mu.shape
        M = sigma.shape[1]
        self.reference = np.array(prior.reference if prior.jacobian is not None else reference, dtype=float)
        self.moved = np.flatnonzero(np.any(sigma != 0, axis=0))  # the motors whose slopes are learned
        Mv = self.moved.size
        self.n_actions, self.n_axes, self.n_motors = A, D, M
        self.n_params = F = A * (1 + Mv)
        jac0 = np.zeros((A, D, M)) if prior.jacobian is None else np.array(prior.jacobian, dtype=float)
        self._jac_fixed = jac0.copy()
        self._jac_fixed[:, :, self.moved] = 0.0  # the slopes of motors no action moves stay the prior's
        self.prior = np.concatenate([prior.mu, np.transpose(jac0[:, :, self.moved], (0, 2, 1)).reshape(A * Mv, D)])
        moves = np.any(sigma != 0, axis=1) | np.any(prior.mu != 0, axis=1)
        P_mu = (spec.transform_sd**2 * (prior.mu @ prior.mu.T) + spec.jacobian_sd**2 * (sigma @ sigma.T)
                + spec.residual_sd**2 * np.diag(moves.astype(float)))
        grad = spec.gradient_sd**2 * (sigma @ sigma.T + np.diag(np.any(sigma != 0, axis=1).astype(float)))
        S0 = np.zeros((F, F))
        S0[:A, :A] = P_mu
        S0[A:, A:] = np.kron(grad, np.eye(Mv))
        if spec.prior_cov is not None:
            if spec.prior_cov.shape == (F, F):
                S0 = spec.prior_cov.copy()
            elif spec.prior_cov.shape == (A, A):
                S0[:A, :A] = spec.prior_cov
            else:
                raise ConfigError("online.prior_cov", list(spec.prior_cov.shape),
                                  f"must be ({A}, {A}) or, for the motor-linear model, ({F}, {F})")
        self._use_prior_cov(S0)
        self._seed = seed
        self.reset(seed)

    # ------------------------------------------------------------------ features

    def _index(self, a: int) -> np.ndarray:
        """The parameters action a's effect depends on: μ_a, then its slopes (1 + M',)."""
        A, Mv = self.n_actions, self.moved.size
        return np.concatenate([[a], A + a * Mv + np.arange(Mv)])

    def _features(self, motors) -> np.ndarray:
        """(1, m − m_ref on the moved motors), shape (1 + M',)."""
        x = np.asarray(motors, dtype=float).reshape(self.n_motors) - self.reference
        return np.concatenate([[1.0], x[self.moved]])

    def _design(self, motors) -> np.ndarray:
        """Φ (A, F): row a is φ(a, m), so Φθ is the table at the references ``motors``."""
        A, Mv = self.n_actions, self.moved.size
        x = self._features(motors)
        out = np.zeros((A, self.n_params))
        out[np.arange(A), np.arange(A)] = 1.0
        for a in range(A):
            out[a, A + a * Mv: A + (a + 1) * Mv] = x[1:]
        return out

    # ------------------------------------------------------------------ the model

    def observe(self, action: int, motors, change) -> None:
        idx, phi = self._index(int(action)), self._features(motors)
        y = np.asarray(change, dtype=float).reshape(self.n_axes)

        def gain_of(P):
            Pphi = P[:, idx] @ phi
            return Pphi, Pphi, float(phi @ Pphi[idx])

        self._kalman(y, phi @ self.m[idx], gain_of)

    def _effects(self, theta):
        """The EffectTable of parameters ``theta`` (F, D)."""
        from .problem import EffectTable

        A, Mv = self.n_actions, self.moved.size
        jac = self._jac_fixed.copy()
        jac[:, :, self.moved] = np.transpose(theta[A:].reshape(A, Mv, self.n_axes), (0, 2, 1))
        return EffectTable(theta[:A].copy(), axes=self.axes, jacobian=jac, reference=self.reference)

    @property
    def effects(self):
        """The current estimate as an EffectTable (μ and J)."""
        return self._effects(self.m)

    def mean(self) -> np.ndarray:
        """μ, the estimated table at the reference m_ref (A, D); :attr:`effects` has the slopes too."""
        return self.m[: self.n_actions].copy()

    def sd(self) -> np.ndarray:
        s = np.sqrt(np.clip(np.diag(self.P)[: self.n_actions], 0.0, None))
        return np.repeat(s[:, None], self.n_axes, axis=1)

    def table(self, error=None, motors=None):
        """The state-dependent table to plan on (an EffectTable with ``jacobian``).

        ``motors``: the decision's references, where ``optimistic`` evaluates each action's
        predictive sd (default m_ref).
        """
        theta = self.m
        if self.optimistic:
            if error is not None and self.spec.optimism != 0.0 and self.missed:
                e = np.asarray(error, dtype=float).reshape(self.n_axes)
                n = float(np.sqrt(e @ e))
                if n != 0.0:
                    X = self._design(self.reference if motors is None else motors)
                    sd = np.sqrt(np.clip(np.einsum("af,fg,ag->a", X, self.P, X), 0.0, None))
                    theta = theta.copy()
                    theta[: self.n_actions] += self.spec.optimism * np.outer(sd, e / n)
        elif self.thompson and self.spec.explore != 0.0:
            theta = self._sample(theta)
        return self._effects(theta)

    def state(self) -> dict:
        return {**super().state(), "jacobian": self.effects.jacobian, "cov": self.P, "surprises": self.surprises}

    def learned_config(self, cfg):
        """``cfg`` with the learned state-dependent table (μ, J, m_ref) and Σ as ``online.prior_cov``."""
        online = replace(cfg.online, method=self.name, model="motor_linear", prior_cov=self.P.copy())
        return cfg.replace(effects=self.effects, online=online)


def make_learner(cfg, method: str | None = None, seed=None) -> EffectModel | None:
    """The learner of a config (``cfg.online``), or of ``method`` when given; None for ``"off"``.

    The prior is the config's table ``cfg.effects.mu``.
    """
    spec: OnlineSpec = cfg.online
    name = spec.method if method is None else method
    if name not in LEARNERS:
        raise ConfigError("online.method", name, f"must be one of {', '.join(LEARNERS)}")
    if name == "off":
        return None
    kind = spec.model if spec.model != "auto" else ("table" if cfg.effects.constant else "motor_linear")
    if kind == "motor_linear" and name != "median":
        return MotorLinearGaussian(cfg.effects, cfg.actions.sigma, cfg.motors.initial, spec,
                                   thompson=name == "thompson", optimistic=name == "optimistic", seed=seed)
    if not cfg.effects.constant:
        raise ConfigError("online.method", name, 'learns a constant table; this config\'s table is motor-linear '
                          '(effects.jacobian): use a Gaussian learner with online.model = "motor_linear"')
    if name == "median":
        return OnlineEffectTable(cfg.effects.mu, window=spec.window, min_samples=spec.min_samples)
    # The hypotheses' mixture; a prior_cov (a calibration's, or an earlier run's posterior) is its joint hypothesis's.
    cls = JointGaussian if spec.structures == ("joint",) else StructuredMixture
    return cls(cfg.effects.mu, cfg.actions.sigma, spec, thompson=name == "thompson",
               optimistic=name == "optimistic", seed=seed)


def learner_seed(seed):
    """The learner's seed for an episode seeded with ``seed`` (a stream independent of the plant's).

    An int or a SeedSequence ``s`` gives ``SeedSequence(s.entropy, spawn_key=s.spawn_key + (0x1EA5,))``
    (``s`` itself is not changed); None gives None (the learner continues its stream); a Generator
    gives a child of its seed sequence.
    """
    if seed is None:
        return None
    if isinstance(seed, np.random.Generator):
        return seed.bit_generator.seed_seq.spawn(1)[0]
    ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    return np.random.SeedSequence(ss.entropy, spawn_key=tuple(ss.spawn_key) + (_LEARNER_STREAM,))
