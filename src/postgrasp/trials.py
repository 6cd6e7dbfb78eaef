"""The trial layer: one closed-loop trial of any config, fully described by a picklable spec.

A :class:`TrialSpec` carries the whole :class:`~postgrasp.problem.Config` it
runs (planner and plant), the target, and where its noise comes from: trial
``spec`` draws from ``SeedSequence(spec.seed, spawn_key=spec.key)``, so its
result depends on the spec alone, never on the executor, the worker count or
the order of execution.  :func:`run_trial` runs one spec, :func:`run_chunk`
runs specs that share a config in lock step (one batched decision per step),
to the bit the same as :func:`run_trial` on each.

This module sits below the executors (:mod:`postgrasp.executors`) and the
protocols built on them (:mod:`postgrasp.experiments`,
:mod:`postgrasp.studies`) and imports neither.
"""

from __future__ import annotations

import hashlib
import weakref
from collections import OrderedDict
from dataclasses import dataclass, fields, is_dataclass
from functools import lru_cache
from pathlib import Path
from typing import Sequence

import numpy as np

from .episode import Episode, run_episode, run_episodes
from .errors import ConfigError
from .metrics import episode_metrics
from .planner import Planner
from .plants import make_plant
from .presets import paper_config
from .problem import Config

__all__ = [
    "TrialSpec",
    "TrialResult",
    "config_trials",
    "config_digest",
    "paper_trial_config",
    "planner_for",
    "run_trial",
    "run_chunk",
    "spec_key",
    "chunk_key",
    "source_hash",
]

#: Paper tasks whose specs may leave out the config (it is then the paper's preset).
PAPER_TASKS = ("tilt", "2d")


@lru_cache(maxsize=None)
def paper_trial_config(task: str, horizon: int, search: str = "auto") -> Config:
    """The paper's config for ``task`` at ``horizon`` with ``search`` (one shared object per triple)."""
    return paper_config(task, horizon=horizon).replace(search=search)


@dataclass(frozen=True)
class TrialSpec:
    """One trial, fully determined by its fields (picklable, for any executor).

    Attributes
    ----------
    task : str
        A label of the problem: ``"tilt"`` or ``"2d"`` for the paper's tasks,
        otherwise free (e.g. the config's name).
    horizon : int
        The prediction horizon H; always ``config.horizon``.
    target : tuple of float
        s_d, degrees.
    seed : int
        Root seed of the plant noise.
    key : tuple of int
        Spawn key of the trial's stream, e.g. (repeat, group, target index, trial).
    group : str
        Which table or cell the trial belongs to (``"single_axis"``, ``"two_dim"``, ...).
    search : str
        The search method; always ``config.search``.
    keep_episode : bool
        Return the whole :class:`~postgrasp.episode.Episode`, not only its metrics.
    config : Config, optional
        The problem the trial runs (planner and plant).  Left out for a paper
        task, it is the paper's preset at ``horizon`` with ``search``; given,
        its horizon and search must equal ``horizon`` and ``search`` (build such
        specs with :meth:`of`).
    policy : str, optional
        Who decides: None is the config's receding-horizon planner (the
        paper's method); otherwise a name of :data:`postgrasp.policies.POLICIES`
        (the baselines: ``"random"``, ``"resolved_rate"``, ...), run by
        :func:`postgrasp.policies.run_policy_trials`.  A policy with its own
        randomness draws it from ``SeedSequence(seed, spawn_key=(*key, 0))``,
        independent of the plant's stream, which stays the same for every policy.
    """

    task: str
    horizon: int
    target: tuple[float, ...]
    seed: int
    key: tuple[int, ...]
    group: str
    search: str = "auto"
    keep_episode: bool = False
    config: Config | None = None
    policy: str | None = None

    def __post_init__(self) -> None:
        if self.config is None:
            if self.task not in PAPER_TASKS:
                raise ConfigError("task", self.task, f"is not a paper task ({', '.join(PAPER_TASKS)}): the spec needs a config")
            object.__setattr__(self, "config", paper_trial_config(self.task, self.horizon, self.search))
        elif (self.config.horizon, self.config.search) != (self.horizon, self.search):
            raise ConfigError(
                "horizon",
                (self.horizon, self.search),
                f"horizon and search must be the config's ({self.config.horizon}, {self.config.search!r})",
            )

    @classmethod
    def of(
        cls,
        config: Config,
        target,
        seed: int,
        key: tuple[int, ...],
        group: str = "trials",
        task: str | None = None,
        keep_episode: bool = False,
        policy: str | None = None,
    ) -> "TrialSpec":
        """A spec that runs ``config`` (its horizon, search and plant) towards ``target``."""
        target = tuple(float(v) for v in np.asarray(target, dtype=float).reshape(-1))
        return cls(task or config.name, config.horizon, target, int(seed), tuple(int(k) for k in key), group,
                   config.search, keep_episode, config, policy)

    @property
    def repeat(self) -> int:
        """The repeat the trial belongs to (the first entry of its spawn key)."""
        return self.key[0]


@dataclass(frozen=True)
class TrialResult:
    """A finished trial: its spec, its metrics and (if asked for) its episode."""

    spec: TrialSpec
    metrics: dict
    episode: Episode | None = None


# ----------------------------------------------------------------------------- identity


def _canonical(value) -> str:
    """A deterministic text of a config's content (dataclasses, arrays, dicts, numbers)."""
    if is_dataclass(value) and not isinstance(value, type):
        inner = ", ".join(f"{f.name}={_canonical(getattr(value, f.name))}" for f in fields(value))
        return f"{type(value).__name__}({inner})"
    if isinstance(value, np.ndarray):
        return f"array({value.dtype.str}, {value.shape}, {value.tobytes().hex()})"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k!r}: {_canonical(value[k])}" for k in sorted(value)) + "}"
    if isinstance(value, (list, tuple)):
        return "(" + ", ".join(_canonical(v) for v in value) + ")"
    return repr(value)


_DIGESTS: "weakref.WeakKeyDictionary[Config, str]" = weakref.WeakKeyDictionary()


def config_digest(cfg: Config) -> str:
    """A digest of everything in ``cfg`` (equal for equal content, whatever the object)."""
    try:
        return _DIGESTS[cfg]
    except KeyError:
        digest = hashlib.sha256(_canonical(cfg).encode()).hexdigest()[:16]
        _DIGESTS[cfg] = digest
        return digest


def source_hash(root: str | Path | None = None) -> str:
    """A digest of the package's source: sha256 over every ``.py`` file under ``root``, 16 hex digits.

    The files are taken in the order of their paths relative to ``root``, each hashed with its path, so
    an edit, a new file, a removed or a renamed one changes it.  ``root`` defaults to the installed
    ``postgrasp`` package, computed once per process (a few milliseconds); a given root is hashed anew
    on every call.  Result stores are keyed by it (:func:`postgrasp.executors.signature`), so results
    of other code are never reused, and every provenance block records it next to the version.
    """
    if root is None:
        return _own_source_hash()
    return _hash_tree(Path(root))


@lru_cache(maxsize=1)
def _own_source_hash() -> str:
    return _hash_tree(Path(__file__).resolve().parent)


def _hash_tree(root: Path) -> str:
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py"), key=lambda p: p.relative_to(root).as_posix()):
        rel = path.relative_to(root).as_posix().encode()
        data = path.read_bytes()
        h.update(b"%d:%s%d:" % (len(rel), rel, len(data)))
        h.update(data)
    return h.hexdigest()[:16]


def _is_paper(spec: TrialSpec) -> bool:
    if spec.task not in PAPER_TASKS:
        return False
    paper = paper_trial_config(spec.task, spec.horizon, spec.search)
    return spec.config is paper or config_digest(spec.config) == config_digest(paper)


def spec_key(spec: TrialSpec) -> tuple:
    """What defines a trial's result, for a store's signature.

    For the paper's tasks on the paper's preset it is the same tuple as
    before specs carried configs (so existing stores still resume); any
    other config adds its :func:`config_digest`.
    """
    base = (spec.task, spec.horizon, spec.target, spec.seed, spec.key, spec.group, spec.search)
    if spec.policy is not None:
        base = (*base, ("policy", spec.policy))
    return base if _is_paper(spec) else (*base, config_digest(spec.config))


def chunk_key(spec: TrialSpec) -> tuple:
    """Specs with equal chunk keys share one planner and can run in lock step."""
    return (spec.task, spec.horizon, spec.search, config_digest(spec.config), spec.policy)


# ----------------------------------------------------------------------------- running

#: Planners kept per process (a worker reuses one across its chunks).
_PLANNER_CACHE = 16
_PLANNERS: "OrderedDict[str, Planner]" = OrderedDict()


def planner_for(cfg: Config) -> Planner:
    """The planner of ``cfg``, built once per process and content (a small LRU cache)."""
    key = config_digest(cfg)
    planner = _PLANNERS.get(key)
    if planner is None:
        planner = Planner(cfg)
        _PLANNERS[key] = planner
        while len(_PLANNERS) > _PLANNER_CACHE:
            _PLANNERS.popitem(last=False)
    else:
        _PLANNERS.move_to_end(key)
    return planner


def _trial_metrics(ep: Episode) -> dict:
    metrics = episode_metrics(ep).as_dict()
    metrics["motor_min"] = float(ep.motors.min())
    metrics["motor_max"] = float(ep.motors.max())
    metrics["reason"] = ep.reason  # why it stopped: success, max_steps, error (a plant error: the grasp was lost)
    return metrics


def _stream(spec: TrialSpec) -> np.random.SeedSequence:
    return np.random.SeedSequence(spec.seed, spawn_key=spec.key)


def run_chunk(specs: Sequence[TrialSpec]) -> list[dict]:
    """Run trials that share a config in lock step; their metrics, in order.

    Each trial's result is the same as :func:`run_trial`'s, to the bit.

    Raises
    ------
    ConfigError
        The specs do not share one config (:func:`chunk_key`).
    """
    if not specs:
        return []
    first = chunk_key(specs[0])
    if any(chunk_key(s) != first for s in specs):
        raise ConfigError("specs", len(specs), "a chunk must share task, horizon, search and config")
    if specs[0].policy is not None:
        from .policies import run_policy_trials

        return [_trial_metrics(ep) for ep in run_policy_trials(specs, [_stream(s) for s in specs])]
    planner = planner_for(specs[0].config)
    plants = [make_plant(planner.cfg) for _ in specs]
    episodes = run_episodes(planner, plants, [s.target for s in specs], [_stream(s) for s in specs], record_terms=False,
                            stop_on_plant_error=True)
    return [_trial_metrics(ep) for ep in episodes]


def run_trial(spec: TrialSpec) -> TrialResult:
    """Run one trial (with its episode if ``spec.keep_episode``)."""
    if spec.policy is not None:
        from .policies import run_policy_trials

        ep = run_policy_trials([spec], [_stream(spec)])[0]
        return TrialResult(spec, _trial_metrics(ep), ep if spec.keep_episode else None)
    planner = planner_for(spec.config)
    ep = run_episode(planner, make_plant(planner.cfg), spec.target, seed=_stream(spec), stop_on_plant_error=True)
    return TrialResult(spec, _trial_metrics(ep), ep if spec.keep_episode else None)


def config_trials(
    config: Config, targets, trials: int, seed: int = 0, repeats: int = 1, group: str = "trials"
) -> list[TrialSpec]:
    """``trials`` trials of ``config`` towards each target, ``repeats`` times.

    Trial ``i`` of target ``t`` in repeat ``r`` draws from
    ``SeedSequence(seed, spawn_key=(r, 0, t, i))``.
    """
    for name, value, low in (("trials", trials, 1), ("repeats", repeats, 1), ("seed", seed, 0)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
            raise ConfigError(name, value, f"must be an integer >= {low}")
    targets = [tuple(float(v) for v in np.asarray(t, dtype=float).reshape(-1)) for t in targets]
    return [
        TrialSpec.of(config, target, seed, (r, 0, t, i), group)
        for r in range(repeats)
        for t, target in enumerate(targets)
        for i in range(trials)
    ]
