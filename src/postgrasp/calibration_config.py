"""Planner config pieces built from an identification (:class:`~postgrasp.calibration.CalibrationResult`).

The identified effect table as a config, the grasp margin's sensitivity to
each motor, closure floors for P_stab, and a predictive margin model.  The
result's methods of the same names call these; ``res`` is always a
:class:`~postgrasp.calibration.CalibrationResult` (not imported here: that
module imports this one).
"""

from __future__ import annotations

import numpy as np

from .errors import ConfigError
from .problem import Config, EffectTable, GraspFloor

__all__ = ["to_config", "config_text", "margin_sensitivity", "grasp_floor", "margin_model", "motor_linear_table"]


def to_config(res, cfg: Config, name: str | None = None) -> Config:
    """``cfg`` with its effect table replaced by the identified one."""
    return cfg.replace(effects=res.table(), name=name or f"{cfg.name}-calibrated")


def motor_linear_table(res, cfg: Config, ridge: float = 1.0) -> EffectTable:
    """A state-dependent table from the probes: per action, the effect linear in the references.

    For each action a and pose axis d, the changes observed from the start states (m_n its references)
    are fitted by least squares, Δs ≈ μ_a + J_a (m_n − m_0), m_0 the grasp's references (start 0):
    ``[effects] jacobian`` and ``reference``, which every search plans with exactly (the effect of each
    action at the references it starts from).  ``ridge`` ≥ 0 shrinks J towards 0: it is added, times
    the number of probes, to the diagonal of the slopes' normal equations (references in degrees), so
    the default 1 is mild where the starts span ±10° or more and strong where they span little; motors
    no start moved get J = 0, and an action with fewer probes than slopes + 2 keeps its median.

    Raises
    ------
    ConfigError
        The result has no start references (an older result), or a ridge that is negative.
    """
    if not (np.isfinite(ridge) and ridge >= 0):
        raise ConfigError("jacobian", ridge, "the ridge must be a number >= 0")
    starts = np.asarray(res.start_motors, dtype=float)
    if starts.ndim != 2 or starts.shape[0] != res.samples.shape[0] or not np.isfinite(starts[0]).all():
        raise ConfigError("jacobian", ridge, "the calibration recorded no start references to fit a Jacobian to")
    m0 = starts[0]
    X = starts - m0[None, :]
    moved = np.flatnonzero(np.ptp(np.where(np.isfinite(X), X, 0.0), axis=0) > 0)
    A, D = res.mu.shape
    M = starts.shape[1]
    mu = np.array(res.mu, dtype=float)
    jac = np.zeros((A, D, M))
    for a in range(A):
        for d in range(D):
            y = res.samples[:, a, d]
            ok = np.isfinite(y) & np.isfinite(X).all(axis=1)
            if ok.sum() < moved.size + 2 or not np.any(cfg.actions.increments[a] != 0):
                continue  # too few probes for a slope (or the null action): the median stands
            Z = np.column_stack([np.ones(int(ok.sum())), X[ok][:, moved]])
            P = np.diag([0.0] + [ridge * ok.sum()] * moved.size)
            beta = np.linalg.solve(Z.T @ Z + P, Z.T @ y[ok])
            mu[a, d] = beta[0]
            jac[a, d, moved] = beta[1:]
    return EffectTable(mu, axes=res.axes, jacobian=jac, reference=m0)


def online_prior(res, cfg: Config) -> np.ndarray:
    """The online learners' prior covariance of the calibrated table, from the calibration's own spread.

    P₀ = diag(s_a²), s_a² the mean over the pose axes of σ²(1 + π/(2n)): σ the spread (scaled MAD) of
    action a's effect across its n kept probes, how far the effect at another state is from the table,
    and σ²π/(2n) the variance of their median, how uncertain the entry itself is
    (``[online] prior_cov``; ``postgrasp calibrate --online-prior``). s_a is at least the learners'
    noise sd (``cfg.online.noise_sd``), so that a calibration of few starts does not freeze the table;
    an action without increment keeps a zero row, as in the structured prior; an action without a kept
    probe takes the largest variance. A learner started on the table then trusts it as far as the
    calibration measured, instead of the structured prior's scales (docs/method.md).

    Raises
    ------
    ConfigError
        (``online_prior``) No probe kept the grasp: there is no spread to measure.
    """
    n = np.asarray(res.kept, dtype=float)[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        var = np.asarray(res.spread, dtype=float) ** 2 * (1 + np.pi / (2 * n))
    finite = np.isfinite(var)
    if not finite.any():
        raise ConfigError("online_prior", None, "no probe kept the grasp: there is no spread to measure")
    var = np.maximum(np.where(finite, var, var[finite].max()).mean(axis=1), cfg.online.noise_sd**2)
    moves = np.any(cfg.actions.increments != 0, axis=1)
    return np.diag(np.where(moves, var, 0.0))


def config_text(res, new: Config, command: str) -> str:
    """The calibrated config ``new`` as a planner config file, with the identification in comments.

    The header names the ``command`` that made it; a comment block gives, per entry, the median,
    spread, confidence interval and the probes kept, and the warning for entries whose interval is
    wider than their value.  Usable as a config file and as ``[planner] file = ...`` of a hand config.
    """
    from .calibration import CONFIDENCE
    from .calibration_report import interval
    from .io.config import dump_config

    moving = np.any(new.actions.increments != 0, axis=1)
    lines = [f"# Effect table calibrated by: {command}",
             f"# per entry: median ± spread (scaled MAD), {CONFIDENCE:.0%} confidence interval of the median; "
             "probes kept / attempted"]
    for a, name in enumerate(res.names):
        cells = "; ".join(f"{ax} {res.mu[a, d]:+.3f} ± {res.spread[a, d]:.3f} {interval(res, a, d)}"
                          for d, ax in enumerate(res.axes))
        lines.append(f"#   {name}: {cells}; kept {int(res.kept[a])}/{int(res.probes[a])}")
    warn = res.warning(moving)
    if warn is not None:
        lines.append(f"# {warn}")
    return "\n".join(lines) + "\n" + dump_config(new)


def margin_sensitivity(res, cfg: Config) -> np.ndarray:
    """Grasp-margin change per unit increment of each motor, shape (M,).

    A least-squares fit of the per-action margin effects to the action set
    (``margin_effect ≈ sigma @ c``); NaN when the plant reports no margin.
    """
    ok = np.isfinite(res.margin_effect)
    if not ok.any():
        return np.full(cfg.actions.n_motors, np.nan)
    c, *_ = np.linalg.lstsq(cfg.actions.sigma[ok], res.margin_effect[ok], rcond=None)
    return c


def grasp_floor(res, cfg: Config, minimum: float, relative: float = 0.2) -> GraspFloor:
    """Closure floors on the motors that carry the grasp margin, for P_stab.

    With the margin modelled as linear in the references around the
    reset grasp, ``margin(m) ≈ margin_0 + Σ_j c_j (m_j − m0_j) / δ``, the
    floor of each motor with ``c_j > relative * max(c)`` is the reference at which
    that motor alone would bring the margin down to ``minimum``; the
    planner's P_stab then penalises going below it.  This is the margin
    expressed in the closure-floor form the 0.1 planner supports.

    Raises
    ------
    ConfigError
        The plant reported no margin.
    """
    c = margin_sensitivity(res, cfg)
    m0 = float(res.margin_start[0]) if res.margin_start.size else float("nan")
    if not np.all(np.isfinite(c)) or not np.isfinite(m0):
        raise ConfigError("grasp_floor", minimum, "the plant reports no grasp margin to build floors from")
    step = cfg.actions.step
    init = cfg.motors.initial
    support, floor = [], []
    cmax = float(np.max(c))
    for j in np.flatnonzero((c > 0) & (c > relative * cmax)):
        f = init[j] + step * (minimum - m0) / c[j]
        support.append(int(j))
        floor.append(float(np.clip(f, cfg.motors.lower, init[j])))
    return GraspFloor(support=tuple(support), floor=np.array(floor))


def check_margin_min(minimum, count: int | None) -> np.ndarray:
    """The minimums of a predictive margin model of ``count`` margin quantities, one per quantity.

    ``count`` is None when the plant reports no margin.  :func:`~postgrasp.calibration.calibrate` checks
    ``--margin-min`` with it on the plant's first observation, before any probe; :func:`margin_model` on the
    result.

    Raises
    ------
    ConfigError
        (``margin_min``) The plant reports no margin, or ``minimum`` is neither one number nor ``count``.
    """
    if not count:
        raise ConfigError("margin_min", minimum, "the plant reports no grasp margin to model")
    gmin = np.asarray(minimum, dtype=float).reshape(-1)
    if gmin.size not in (1, count):
        raise ConfigError("margin_min", gmin.tolist(), f"must be one number or {count}, one per margin quantity")
    return np.broadcast_to(gmin, (count,)).copy()


def margin_model(res, cfg: Config, minimum, scale=0.25, key: str = "margin",
                 bandwidth: float | None = None) -> GraspFloor:
    """``cfg.grasp`` plus a predictive margin: the identified per-action margin changes.

    The planner then predicts the margin over the horizon,
    ĝ_h = g_k + Σ_{j<h} Δg_{a_j}, and P_stab penalises ĝ_h below ``minimum``.

    With ``bandwidth`` (degrees) the model depends on the state: every start
    state of the calibration is an anchor (``[grasp] margin_anchors``) with the
    changes observed there (a probe that lost the grasp counts as the margin
    falling to zero; an action not probed there takes the median change), and
    each decision predicts with their kernel average at its references
    (:meth:`~postgrasp.problem.GraspFloor.margin_at`).

    Raises
    ------
    ConfigError
        The plant reported no margin.
    """
    eff = res.margin_effect
    if not np.any(np.isfinite(eff)):
        check_margin_min(minimum, None)
    eff = np.where(np.isfinite(eff), eff, 0.0).reshape(eff.shape[0], -1)
    K = eff.shape[1]
    gmin = check_margin_min(minimum, K)
    state = {}
    if bandwidth is not None:
        samples = np.asarray(res.margin_samples, dtype=float)
        rows = np.flatnonzero(np.isfinite(res.start_motors).all(axis=1)) if samples.ndim == 3 else np.zeros(0, int)
        if rows.size == 0 or samples.shape[1:] != eff.shape:
            raise ConfigError("margin_bandwidth", bandwidth, "the calibration recorded no margin changes per start state")
        per = samples[rows]
        state = dict(margin_anchors=np.asarray(res.start_motors, dtype=float)[rows],
                     margin_anchor_effect=np.where(np.isfinite(per), per, eff[None]), margin_bandwidth=bandwidth)
    return GraspFloor(
        support=cfg.grasp.support,
        floor=cfg.grasp.floor,
        margin_effect=eff,
        margin_min=gmin,
        margin_scale=np.broadcast_to(np.asarray(scale, dtype=float), (K,)).copy(),
        margin_key=key,
        **state,
    )
