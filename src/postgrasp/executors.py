"""Executors for many trials: serial, a local process pool, or a Ray cluster; and a resumable store.

They run any :class:`~postgrasp.trials.TrialSpec`, whatever config it carries
(the paper's presets or a user's config file).

Whatever runs the trials, every trial draws from its own seed stream
(``SeedSequence(seed, spawn_key=key)``), chunks are formed the same way, and
results are put back in the order of the specs, so the numbers are identical to
the bit for any executor and any number of workers.

Trials are written to the store as their chunk finishes; a rerun with the same
specs skips the trials already in the store, so an interrupted run resumes.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from multiprocessing import get_context
from pathlib import Path
from typing import Callable, Iterable, Sequence

from .errors import InputError
from .trials import TrialResult, TrialSpec, chunk_key, run_chunk, source_hash, spec_key

__all__ = ["EXECUTORS", "TrialStore", "chunks_of", "run_specs", "signature"]

EXECUTORS = ("local", "ray")
#: Trials per chunk (one lock-step batch) when serial, and the smallest chunk otherwise.
CHUNK = 20
#: The largest chunk handed to a worker.
MAX_CHUNK = 200
#: The chunk of a physics plant's trials when parallel: their time is the physics, which lock step does not
#: batch, so small chunks balance the workers (an out-of-reach target's 50-step trials would otherwise
#: leave one worker waiting on another's chunk).
PHYSICS_CHUNK = 2


def settings_signature(specs: Sequence[TrialSpec]) -> str:
    """A digest of a run's settings: the specs and the package version (the code aside)."""
    from . import __version__

    h = hashlib.sha256(__version__.encode())
    for s in specs:
        h.update(repr(spec_key(s)).encode())
    return h.hexdigest()[:16]


def signature(specs: Sequence[TrialSpec], source: str | None = None) -> str:
    """A digest of what defines a run: its settings and the code, ``source`` (default :func:`source_hash`)."""
    source = source_hash() if source is None else source
    return hashlib.sha256(f"{settings_signature(specs)}:{source}".encode()).hexdigest()[:16]


class TrialStore:
    """Finished trials as JSON lines: a header with the run's signature, then one line per trial.

    A line cut short by a killed process is ignored when the store is read.  A store of the same
    settings from other code (another :func:`~postgrasp.trials.source_hash`) is not reused: it is
    started over, and :attr:`restarted` says why.
    """

    def __init__(self, path: str | Path, specs: Sequence[TrialSpec], fresh: bool = False):
        self.path = Path(path)
        self.source = source_hash()
        self.settings = settings_signature(specs)
        self.sig = signature(specs, self.source)
        self.total = len(specs)
        self.done: dict[int, dict] = {}
        self.restarted: str | None = None
        if self.path.exists() and not fresh:
            self._load()
        if not self.path.exists() or fresh or self.restarted:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            with open(self.path, "w", encoding="utf-8") as fh:
                fh.write(json.dumps({"postgrasp_trials": 1, "signature": self.sig, "settings": self.settings,
                                     "source": self.source, "total": self.total}) + "\n")

    def _load(self) -> None:
        with open(self.path, encoding="utf-8") as fh:
            lines = fh.read().split("\n")
        try:
            head = json.loads(lines[0])
        except (json.JSONDecodeError, IndexError):
            raise InputError("store", str(self.path.parent), f"{self.path.name} is not a postgrasp trial store") from None
        if head.get("signature") != self.sig and head.get("settings", head.get("signature")) == self.settings:
            self.restarted = (f"{self.path} holds trials of these settings from other code (source "
                              f"{head.get('source', 'unrecorded')}, now {self.source}): starting over")
            return
        if head.get("signature") != self.sig:
            raise InputError(
                "store",
                str(self.path.parent),
                f"{self.path.name} holds trials of a different run; use another folder, or fresh=True to start over",
            )
        for line in lines[1:]:
            if not line:
                continue
            try:
                row = json.loads(line)
            except json.JSONDecodeError:
                continue  # the line in flight when a run was killed
            self.done[int(row["i"])] = row["m"]

    def add(self, rows: Iterable[tuple[int, dict]]) -> None:
        """Append finished trials and flush them to disk."""
        rows = list(rows)
        with open(self.path, "a", encoding="utf-8") as fh:
            for i, metrics in rows:
                fh.write(json.dumps({"i": i, "m": metrics}) + "\n")
            fh.flush()
            os.fsync(fh.fileno())
        for i, metrics in rows:
            self.done[i] = metrics


def chunks_of(specs: Sequence[TrialSpec], todo: Iterable[int], size: int = CHUNK) -> list[list[int]]:
    """Group spec indices into chunks sharing a config (:func:`~postgrasp.trials.chunk_key`), in spec order."""
    groups: dict[tuple, list[int]] = {}
    for i in todo:
        groups.setdefault(chunk_key(specs[i]), []).append(i)
    out = []
    for idx in groups.values():
        out.extend(idx[k : k + size] for k in range(0, len(idx), size))
    return out


def run_specs(
    specs: Sequence[TrialSpec],
    *,
    workers: int = 1,
    executor: str = "local",
    address: str | None = None,
    store: TrialStore | None = None,
    progress: Callable[[int, int], None] | None = None,
    runner: Callable[[Sequence[TrialSpec]], list[dict]] = run_chunk,
    chunk: int | None = None,
) -> list[TrialResult]:
    """Run every spec not already in ``store``; return all results in spec order.

    Parameters
    ----------
    workers : int
        Processes (local) or CPUs (Ray) to use; 1 runs serially in this process.
    executor : {"local", "ray"}
        ``"ray"`` needs the ``ray`` extra; ``address`` joins an existing cluster
        (otherwise a local Ray instance is started).
    store : TrialStore, optional
        Where finished trials are written as they finish (and read from on resume).
    runner : callable, optional
        What runs a chunk of specs sharing a config and returns one JSON-able dict per spec, in order:
        :func:`~postgrasp.trials.run_chunk` (default), or another module-level function (picklable, for
        the pool and Ray), e.g. :func:`postgrasp.reach.run_reach_chunk`.  A store holds one runner's dicts:
        give its specs a ``group`` of their own.
    chunk : int, optional
        Trials per chunk, whatever the executor (default: :data:`CHUNK` serially; in parallel
        :data:`PHYSICS_CHUNK` for physics plants and larger chunks for the table plant).  A chunk is
        what is saved at once: an interrupted run loses at most the chunks in flight.
    """
    if executor not in EXECUTORS:
        raise InputError("executor", executor, f"must be one of {', '.join(EXECUTORS)}")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise InputError("workers", workers, "must be an integer >= 1")
    done: dict[int, dict] = dict(store.done) if store is not None else {}
    todo = [i for i in range(len(specs)) if i not in done]
    # Larger chunks amortise the per-task cost of a pool or of Ray; chunking never changes a result.
    if isinstance(chunk, bool) or not (chunk is None or isinstance(chunk, int) and chunk >= 1):
        raise InputError("chunk", chunk, "must be an integer >= 1")
    if chunk is not None:
        chunks = chunks_of(specs, todo, chunk)
    elif workers == 1 and executor == "local":
        chunks = chunks_of(specs, todo, CHUNK)
    else:
        physics = [i for i in todo if specs[i].config.plant.kind != "table"]
        table = [i for i in todo if specs[i].config.plant.kind == "table"]
        size = int(min(MAX_CHUNK, max(CHUNK, len(table) // (8 * workers))))
        chunks = chunks_of(specs, physics, PHYSICS_CHUNK) + chunks_of(specs, table, size)
    total = len(specs)

    def finished(idx: list[int], metrics: list[dict]) -> None:
        rows = list(zip(idx, metrics))
        if store is not None:
            store.add(rows)
        done.update(rows)
        if progress is not None:
            progress(len(done), total)

    if progress is not None and done:
        progress(len(done), total)
    if executor == "ray":
        _run_ray(specs, chunks, workers, address, finished, runner)
    elif workers == 1 or len(chunks) <= 1:
        for idx in chunks:
            finished(idx, runner([specs[i] for i in idx]))
    else:
        _run_pool(specs, chunks, workers, finished, runner)
    return [TrialResult(specs[i], done[i]) for i in range(len(specs))]


def _run_pool(specs, chunks, workers, finished, runner=run_chunk) -> None:
    # fork (Linux) needs no importable __main__ and starts at once; spawn elsewhere.
    method = "fork" if sys.platform.startswith("linux") else "spawn"
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=get_context(method))
    try:
        pending = {pool.submit(runner, [specs[i] for i in idx]): idx for idx in chunks}
        while pending:
            ready, _ = wait(pending, return_when=FIRST_COMPLETED)
            for fut in ready:
                finished(pending.pop(fut), fut.result())
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def _run_ray(specs, chunks, workers, address, finished, runner=run_chunk) -> None:
    try:
        import ray
    except ModuleNotFoundError:
        raise InputError("executor", "ray", "needs the ray extra: pip install 'postgrasp[ray]'") from None
    started = False
    if not ray.is_initialized():
        kwargs = dict(include_dashboard=False, log_to_driver=False, configure_logging=False)
        if address:
            ray.init(address=address, **kwargs)
        else:
            ray.init(num_cpus=workers, **kwargs)
        started = True
    try:
        remote = ray.remote(num_cpus=1)(runner)
        pending = {remote.remote([specs[i] for i in idx]): idx for idx in chunks}
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                finished(pending.pop(ref), ray.get(ref))
    finally:
        if started:
            ray.shutdown()
