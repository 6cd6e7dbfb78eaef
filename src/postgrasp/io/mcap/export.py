"""A log as text and tables: :func:`summary_text`, :func:`export_csv`."""

from __future__ import annotations

import csv
import os
from pathlib import Path

import numpy as np

from ...costs import TERM_NAMES
from ...errors import InputError, LogError
from ...loop import TIMING_KEYS
from .reader import RunLog, log_episode

__all__ = ["summary_text", "stop_text", "export_csv"]


def stop_text(reason: str, message: str) -> str:
    """``success after 10 steps, ...`` (a message that starts with its reason is not repeated), else
    ``reason: message``."""
    return message if message.startswith(reason) else f"{reason}: {message}"


def summary_text(log: RunLog) -> str:
    """A few lines: what ran, how it ended, the metrics, faults and timing."""
    from ...metrics import episode_metrics

    m = log.meta
    lines = [f"{log.path}: {m.get('source', '?')} of {m.get('name', '?')}, target {m.get('target')}"
             + (" (dry run)" if m.get("dry_run") else "")]
    if log.stop is not None:
        lines.append("stop: " + stop_text(log.stop["reason"], log.stop.get("message", "")))
    else:
        lines.append("stop: none (the log was cut short: the process was killed or crashed)")
    if log.probes:
        kept = sum(1 for p in log.probes if p.get("kept"))
        why: dict[str, int] = {}
        for p in log.probes:
            if not p.get("kept"):
                why[p.get("reason")] = why.get(p.get("reason"), 0) + 1
        lines.append(f"probes: {len(log.probes)} ({kept} kept; rejected: "
                     + (", ".join(f"{k} x{n}" for k, n in sorted(why.items())) or "none") + ")")
    try:
        if log.probes:  # a calibration's steps are probes, not a planned episode
            raise LogError(f"steps {len(log.observations)} (probing moves)")
        ep, _cfg = log_episode(log)
    except LogError as exc:
        lines.append(str(exc))
        return "\n".join(lines) + "\n"
    mt = episode_metrics(ep)
    # Action energy counts the executed actions (none in a dry run, whose poses are the table's predictions).
    executed = {int(c["k"]) for c in log.commands if c.get("executed")}
    sig = ep.sigma
    energy = sum(float(sig[a] @ sig[a]) for k, a in enumerate(ep.actions) if k in executed)
    head = "predicted episode (dry run: nothing moved): " if m.get("dry_run") else ""
    planned = f" ({mt.action_energy:g} planned)" if energy != mt.action_energy else ""
    lines.append(f"{head}steps {mt.steps}, final error {mt.final_error:.3f}°, average error {mt.average_error:.3f}°, "
                 f"action energy {energy:g}{planned}, switches {mt.switches}, success {mt.success}")
    if log.faults:
        kinds: dict[str, int] = {}
        for f in log.faults:
            kinds[f["kind"]] = kinds.get(f["kind"], 0) + 1
        lines.append("faults: " + ", ".join(f"{k} x{n}" for k, n in sorted(kinds.items())))
        lines.append(f"last fault (step {log.faults[-1]['k']}): {log.faults[-1]['kind']}: {log.faults[-1]['message']}")
    else:
        lines.append("faults: none")
    over = [t["overhead"] for t in log.timings if "overhead" in t]
    plan = [t["plan"] for t in log.timings if "plan" in t]
    timing = []  # each part only when it has data: a 0-step log has no plan timing (and maybe none at all)
    if plan:
        timing.append(f"plan median {np.median(plan):.2f} ms")
    if over:
        timing.append(f"loop overhead median {np.median(over):.2f} ms, p99 {np.percentile(over, 99):.2f} ms")
    if timing:
        lines.append("timing per step: " + ", ".join(timing))
    return "\n".join(lines) + "\n"


def export_csv(log: RunLog, folder) -> list[Path]:
    """Write ``steps.csv`` (one row per observation, with its decision and timing) and ``faults.csv``.

    Columns and types: ``postgrasp/schemas/log-steps.schema.json`` and ``log-faults.schema.json``
    (docs/results.md); booleans are True/False, a missing number an empty field (NaN in pandas).
    """
    out = Path(folder)
    if out.exists() and not out.is_dir():
        raise InputError("csv", str(folder), "exists and is not a folder")
    out.mkdir(parents=True, exist_ok=True)
    axes, motors, names = log.meta["axes"], log.meta["motors"], log.meta["actions"]
    obs, plans = log.by_k(log.observations), log.by_k(log.plans)
    cmds, tim = log.by_k(log.commands), log.by_k(log.timings)
    tkeys = TIMING_KEYS
    header = (["k", "stamp"] + [f"pose_{a}" for a in axes] + ["error"] + [f"ref_{m}" for m in motors]
              + [f"present_{m}" for m in motors] + [f"current_{m}_ma" for m in motors]
              + ["action", "action_name", "cost"] + [f"cost_{t}" for t in TERM_NAMES]
              + [f"cmd_{m}" for m in motors] + ["clamped", "executed"] + [f"{t}_ms" for t in tkeys])
    rows = []
    for k in sorted(obs):
        o, p, c, t = obs[k], plans.get(k), cmds.get(k), tim.get(k, {})
        M = len(motors)
        rows.append([k, o["stamp"], *o["pose"], o["error"], *o["refs"], *(o.get("present") or [""] * M),
                     *(o.get("currents") or [""] * M),
                     *([p["first"], names[p["first"]], p["cost"], *[p["terms"][n] for n in TERM_NAMES]]
                       if p else [""] * (3 + len(TERM_NAMES))),
                     # no command (the last observation, or a stop before it): nothing clamped or executed,
                     # so the two columns stay booleans for pandas (docs/results.md)
                     *((c["refs"] + [bool(c["clamped"]), bool(c["executed"])]) if c else [""] * M + [False, False]),
                     *[t.get(n, "") for n in tkeys]])
    files = []
    fault_rows = [[f["k"], f["kind"], f["message"]] for f in log.faults]
    for name, head, body in (("steps.csv", header, rows), ("faults.csv", ["k", "kind", "message"], fault_rows)):
        path = out / name
        tmp = path.with_suffix(".csv.tmp")
        with open(tmp, "w", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh)
            w.writerow(head)
            w.writerows(body)
        os.replace(tmp, path)
        files.append(path)
    return files
