"""Result tables: Markdown next to the paper's values (and of the horizon study), JSON, and flat CSV tables."""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ..costs import TERM_NAMES
from ..experiments import TABLE_METRICS
from ..presets import PAPER_SWITCHES, PAPER_TABLE2, PAPER_TABLE3
from ..trials import config_digest

__all__ = ["table2_markdown", "table3_markdown", "horizon_markdown", "horizon_study_markdown", "to_json", "csv_text",
           "trial_rows", "trials_csv", "episode_rows", "reach_rows", "summary_rows",
           "calibration_rows", "SCHEMAS", "schema"]

_HEAD = "| Target (°) | Final error (°) | Average error (°) | Steps | Action energy | Success |"
_RULE = "|---|---|---|---|---|---|"


def _cell(stat: dict, repeats: int, paper: float | None, digits: int = 2, table: dict | None = None) -> str:
    text = f"{stat['mean']:.{digits}f}"
    if repeats > 1:
        text += f" ± {stat['sd']:.{digits}f}"
    refs = [] if paper is None else [f"{paper:.2f}"]
    if table is not None:
        refs.append(f"table {table['mean']:.{digits}f}")
    if refs:
        text += f" ({'; '.join(refs)})"
    return text


def _target(t: list[float]) -> str:
    if len(t) == 1:
        return f"{t[0]:g}"
    return "[" + ", ".join(f"{v:g}" for v in t) + "]"


#: How the tables name a trial's stop reason.
OUTCOME_WORDS = {"success": "converged", "max_steps": "step limit", "error": "grasp lost"}


def _outcomes(row: dict) -> str:
    out = row.get("outcomes") or {}
    return ", ".join(f"{OUTCOME_WORDS.get(k, k)} {n}" for k, n in out.items() if n)


def _success(row: dict, table: dict | None) -> str:
    text = f"{100 * row['success_rate']['mean']:.0f} %"
    return text if table is None else text + f" (table {100 * table['success_rate']['mean']:.0f} %)"


def _physics(doc: dict) -> bool:
    """A run on another plant than the table plant: its tables add the table plant's values and the outcomes."""
    return "table_plant" in doc


def _table(rows: list[dict], paper: dict, repeats: int, title: str, table_rows: list[dict] | None = None) -> str:
    head, rule = _HEAD, _RULE
    if table_rows is not None:
        head, rule = head + " Outcomes |", rule + "---|"
    lines = [title, "", head, rule]
    for k, row in enumerate(rows):
        ref = paper.get(tuple(float(v) for v in row["target"]))
        tab = table_rows[k] if table_rows is not None else None
        cells = [_cell(row[m], repeats, ref[i] if ref else None, table=tab[m] if tab else None)
                 for i, m in enumerate(TABLE_METRICS)]
        line = f"| {_target(row['target'])} | " + " | ".join(cells) + f" | {_success(row, tab)} |"
        if tab is not None:
            line += f" {_outcomes(row)} |"
        lines.append(line)
    return "\n".join(lines) + "\n"


def _note(doc: dict) -> str:
    r = doc["repeats"]
    spread = f"mean ± sd across {r} repeats" if r > 1 else "one run"
    if _physics(doc):
        return (
            f"\n{doc['trials']} trials per target on the {doc['plant']} plant ({doc.get('plant_note', '')}), {spread}, "
            f"seed {doc['seed']}; in parentheses the paper's value, then the table plant's (eq. 3, the paper's "
            "Table 1; same protocol, seed and trials). Means are over every trial, converged or not; outcomes: "
            "converged, step limit (50 steps without reaching the threshold), grasp lost (the plant failed).\n"
        )
    return (
        f"\n{doc['trials']} trials per target, {spread}, seed {doc['seed']}; the paper's value in parentheses.\n"
    )


def _table_rows(doc: dict, key: str) -> list[dict] | None:
    return doc["table_plant"][key] if _physics(doc) else None


def table2_markdown(doc: dict) -> str:
    """Table 2 (single-axis) as Markdown."""
    return _table(doc["single_axis"], PAPER_TABLE2, doc["repeats"], "Table 2. Single-axis pose adjustment"
                  + _on(doc), _table_rows(doc, "single_axis")) + _note(doc)


def table3_markdown(doc: dict) -> str:
    """Table 3 (2-D) as Markdown."""
    return _table(doc["two_dim"], PAPER_TABLE3, doc["repeats"], "Table 3. Two-dimensional pose adjustment"
                  + _on(doc), _table_rows(doc, "two_dim")) + _note(doc)


def _on(doc: dict) -> str:
    return f", {doc['plant']} plant" if _physics(doc) else ""


def horizon_markdown(doc: dict) -> str:
    """The H = 1 vs H = 3 comparison (2-D task) as Markdown."""
    r = doc["repeats"]
    physics = _physics(doc)
    lines = [
        "Horizon comparison, 2-D task (mean over all targets and trials)" + _on(doc),
        "",
        "| H | Switches | Final error (°) | Average error (°) | Steps | Action energy | Success |"
        + (" Outcomes |" if physics else ""),
        "|---|---|---|---|---|---|---|" + ("---|" if physics else ""),
    ]
    for k, row in enumerate(doc["horizon_comparison"]):
        h = row["horizon"]
        tab = doc["table_plant"]["horizon_comparison"][k] if physics else None
        cells = [_cell(row["switches"], r, PAPER_SWITCHES.get(h), table=tab["switches"] if tab else None)]
        cells += [_cell(row[m], r, None, table=tab[m] if tab else None) for m in TABLE_METRICS]
        line = f"| {h} | " + " | ".join(cells) + f" | {_success(row, tab)} |"
        if physics:
            line += f" {_outcomes(row)} |"
        lines.append(line)
    return "\n".join(lines) + "\n" + _note(doc)


def horizon_study_markdown(doc: dict) -> str:
    """The horizon study (:func:`postgrasp.studies.horizon_summary`) as a Markdown table."""
    r = doc["repeats"]

    def cell(stat, digits=2):
        return f"{stat['mean']:.{digits}f}" + (f" ± {stat['sd']:.{digits}f}" if r > 1 else "")

    lines = [
        f"Horizon study: {doc['episodes']} episodes ({doc['trials']} trials per target, {r} repeat(s), seed {doc['seed']})",
        "",
        "| task | H | switches | steps | action energy | final error (°) | average error (°) | success | latency median (ms) | latency p99 (ms) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in doc["rows"]:
        lat = row.get("latency_ms", {})
        lines.append(
            f"| {row['task']} | {row['horizon']} | {cell(row['switches'])} | {cell(row['steps'])} | "
            f"{cell(row['action_energy'])} | {cell(row['final_error'])} | {cell(row['average_error'])} | "
            f"{100 * row['success_rate']['mean']:.1f} % | {lat.get('median', float('nan')):.3f} | "
            f"{lat.get('p99', float('nan')):.3f} |"
        )
    return "\n".join(lines) + "\n"


def to_json(doc: Any) -> str:
    """Stable, indented JSON."""
    return json.dumps(doc, indent=2, sort_keys=False) + "\n"


def adapt_study_markdown(doc: dict) -> str:
    """The adaptation study (:func:`postgrasp.adapt_study.adapt_summary`) as Markdown tables."""
    r = doc["repeats"]

    def cell(stat, digits=2, scale=1.0):
        return f"{scale * stat['mean']:.{digits}f}" + (f" ± {scale * stat['sd']:.{digits}f}" if r > 1 else "")

    lines = [
        f"Adaptation study: {sum(row['episodes'] for row in doc['rows'])} episodes, {r} repeat(s). "
        "Success in %, steps of every episode (a failure counts its 50), steps relative to the oracle's.",
        "",
        "| mismatch | learner | success (%) | steps | × oracle steps | action energy | final error (°) |",
        "|---|---|---|---|---|---|---|",
    ]
    for row in doc["rows"]:
        ratio = row["steps_vs_oracle"]
        lines.append(
            f"| {row['mismatch']} | {row['learner']} | {cell(row['success'], 1, 100.0)} | {cell(row['steps'], 1)} | "
            f"{'–' if ratio is None else f'{ratio:.2f}'} | {cell(row['action_energy'], 1)} | {cell(row['final_error'])} |"
        )
    lines += ["", "Mismatches:", ""]
    lines += [f"- `{name}`: {what}" for name, what in doc["mismatches"].items()
              if any(row["mismatch"] == name for row in doc["rows"])]
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------- flat tables (CSV)
#
# Every JSON document a command writes comes with a flat table next to it, one pandas call away
# (``pd.read_csv``): booleans as True/False, missing numbers as empty fields (NaN), one type per column.
# The columns are documented in docs/results.md and by the JSON Schemas in postgrasp/schemas/.


def _csv_cell(value) -> str:
    """A CSV field: True/False, exact floats (repr), empty for None and NaN."""
    if value is None:
        return ""
    if isinstance(value, (bool, np.bool_)):
        return "True" if value else "False"
    if isinstance(value, (float, np.floating)):
        return "" if math.isnan(value) else repr(float(value))
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    return str(value)


def csv_text(rows: Sequence[Mapping[str, Any]], columns: Sequence[str] | None = None) -> str:
    """``rows`` (dicts) as CSV text; ``columns`` default to every key, in first-seen order.

    A row without a column leaves its field empty (NaN in pandas).
    """
    if columns is None:
        columns = list(dict.fromkeys(k for row in rows for k in row))
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for row in rows:
        w.writerow([_csv_cell(row.get(c)) for c in columns])
    return buf.getvalue()


def _target_columns(axes: Sequence[str], target) -> dict:
    return {f"target_{a}": float(v) for a, v in zip(axes, target)}


#: The identity columns of :func:`trial_rows`, before the targets and the metrics.
TRIAL_ID = ("trial_index", "task", "group", "policy", "horizon", "search", "plant", "config", "config_digest", "seed",
            "repeat", "key")


def trial_rows(results) -> list[dict]:
    """One row per trial (:class:`~postgrasp.trials.TrialResult`): who ran what, towards which target, and its metrics.

    The columns: ``trial_index`` (the trial's place in the run), ``task``, ``group``, ``policy``
    (``planner`` for the receding-horizon planner), ``horizon``, ``search``, ``plant``, ``config``
    (its name), ``config_digest`` (:func:`postgrasp.trials.config_digest`), ``seed``, ``repeat``,
    ``key`` (the spawn key, space-separated), ``target_<axis>`` per pose axis (empty for an axis the
    trial's config lacks), then the metrics (``final_error``, ``average_error``, ``steps``,
    ``action_energy``, ``switches``, ``success``, ``motor_min``, ``motor_max``, ``reason``).
    """
    rows = []
    for i, res in enumerate(results):
        s, cfg = res.spec, res.spec.config
        row = {"trial_index": i, "task": s.task, "group": s.group, "policy": s.policy or "planner",
               "horizon": s.horizon, "search": s.search, "plant": cfg.plant.kind, "config": cfg.name,
               "config_digest": config_digest(cfg), "seed": s.seed, "repeat": s.repeat,
               "key": " ".join(str(k) for k in s.key), **_target_columns(cfg.effects.axes, s.target)}
        clash = set(row) & set(res.metrics)
        if clash:
            raise ValueError(f"trial metrics {sorted(clash)} clash with the table's columns")
        rows.append({**row, **res.metrics})
    return rows


def trials_csv(results) -> str:
    """:func:`trial_rows` as CSV (``DIR/trials.csv`` of ``reproduce`` and ``study``)."""
    rows = trial_rows(results)
    keys = list(dict.fromkeys(k for row in rows for k in row))
    targets = [k for k in keys if k.startswith("target_")]
    return csv_text(rows, list(TRIAL_ID) + targets + [k for k in keys if k not in TRIAL_ID and k not in targets])


def episode_rows(ep, cfg, seed: int, plans: Sequence[Mapping[str, Any]] | None = None) -> list[dict]:
    """One row per observation of an episode (``simulate --out X.json`` writes them to ``X.csv``).

    Row ``k`` is step k: the pose s_k, its error, the motor references m_k, then the decision taken
    there (``action``, ``action_name``, ``cost``, ``cost_<term>``, ``plan``: the planned sequence,
    space-separated), empty on the last row (no decision follows it).  Every row repeats the run's
    ``config``, ``config_digest``, ``seed`` and ``target_<axis>``, so tables of many runs concatenate.
    """
    axes, motors, names = cfg.effects.axes, cfg.actions.motors, cfg.actions.names
    head = {"config": cfg.name, "config_digest": config_digest(cfg), "seed": int(seed),
            **_target_columns(axes, ep.target)}
    errors = np.linalg.norm(ep.poses - ep.target, axis=1)
    rows = []
    for k in range(len(ep.poses)):
        row = {"k": k, **head, **{f"pose_{a}": float(v) for a, v in zip(axes, ep.poses[k])}, "error": float(errors[k]),
               **{f"ref_{m}": float(v) for m, v in zip(motors, ep.motors[k])}}
        last = k >= len(ep.actions)
        row["action"] = None if last else int(ep.actions[k])
        row["action_name"] = None if last else names[int(ep.actions[k])]
        row["cost"] = None if last else float(ep.costs[k])
        for j, t in enumerate(TERM_NAMES):
            row[f"cost_{t}"] = None if last or k >= len(ep.terms) else float(ep.terms[k, j])
        row["plan"] = None if last or plans is None else " ".join(plans[k]["sequence"])
        row["success"] = bool(ep.success)
        row["reason"] = ep.reason
        rows.append(row)
    return rows


def reach_rows(doc: Mapping[str, Any], digest: str) -> list[dict]:
    """One row per trial of ``postgrasp reach`` (``--out X.json`` writes them to ``X.csv``).

    The columns: ``config``, ``config_digest``, ``plant``, ``horizon``, ``seed`` (the run's root seed),
    ``trial``, ``target_<axis>``, ``outcome``, ``success``, ``steps``, ``final_error``, ``min_error``,
    ``final_<axis>``, ``min_margin``, ``wall_s``, ``detail`` (empty numbers for a trial whose grasp was lost).
    """
    axes = doc["axes"]
    rows = []
    for rec in doc["records"]:
        final = rec.get("final_pose") or [None] * len(axes)
        rows.append({"config": doc["config"], "config_digest": digest, "plant": doc["plant"], "horizon": doc["horizon"],
                     "seed": doc["seed"], "trial": rec["trial"], **_target_columns(axes, rec["target"]),
                     "outcome": rec["outcome"], "success": bool(rec["success"]),
                     "steps": None if rec.get("steps") is None else float(rec["steps"]),
                     "final_error": rec.get("final_error"), "min_error": rec.get("min_error"),
                     **{f"final_{a}": v for a, v in zip(axes, final)},
                     "min_margin": rec.get("min_margin"), "wall_s": rec.get("wall_s"), "detail": rec.get("detail")})
    return rows


#: The JSON Schemas shipped in ``postgrasp/schemas`` (docs/results.md), by the file they describe.
SCHEMAS = {
    "results.json": "results.schema.json",
    "results.csv": "results-rows.schema.json",
    "horizon_study.csv": "horizon-study-rows.schema.json",
    "baselines.csv": "baselines-rows.schema.json",
    "adapt_study.csv": "adapt-rows.schema.json",
    "calibration.csv": "calibration-rows.schema.json",
    "trials.csv": "trials.schema.json",
    "trials.jsonl": "trials-store.schema.json",
    "episode.json": "episode.schema.json",
    "episode.csv": "episode-steps.schema.json",
    "reach.csv": "reach-trials.schema.json",
    "steps.csv": "log-steps.schema.json",
    "faults.csv": "log-faults.schema.json",
}


def schema(name: str) -> dict:
    """The JSON Schema ``name`` (a file of ``postgrasp/schemas``, e.g. ``"trials.schema.json"``), as a dict.

    For a CSV file the schema describes one row, as ``pandas.read_csv(...).to_dict("records")`` gives it
    (NaN read as None).
    """
    from importlib.resources import files

    return json.loads(files("postgrasp").joinpath("schemas", name).read_text(encoding="utf-8"))


# ----------------------------------------------------------------------------- summary tables (the JSON documents' rows)


def _flat(row: Mapping[str, Any], axes: Sequence[str]) -> dict:
    """A summary row made flat: ``{mean, sd}`` -> ``k_mean``, ``k_sd``; the target -> ``target_<axis>``;
    another dict of numbers -> ``k_<key>``; nested rows (``per_target``) are left out."""
    out: dict = {}
    for k, v in row.items():
        if k == "target":
            out.update(_target_columns(axes, v))
        elif isinstance(v, Mapping):
            if all(not isinstance(x, (Mapping, list)) for x in v.values()):
                out.update({f"{k}_{sub}": x for sub, x in v.items()})
        elif not isinstance(v, list):
            out[k] = v
    return out


def _reproduce_rows(doc: Mapping[str, Any], plant: str) -> list[dict]:
    axes = {"single_axis": ("tilt",), "two_dim": ("tilt", "rotation"), "horizon_comparison": ()}
    rows = []
    for table, names in axes.items():
        for row in doc[table]:
            base = {"table": table, "plant": plant, "horizon": 3, "seed": doc["seed"], "repeats": doc["repeats"],
                    "trials": doc["trials"], "target_tilt": None, "target_rotation": None}  # empty: not an axis
            rows.append({**base, **_flat(row, names)})
    return rows


def summary_rows(kind: str, doc: Mapping[str, Any]) -> list[dict]:
    """The rows of a command's JSON document as flat dicts (``X.csv`` next to ``X.json``).

    ``kind`` is the document: ``"reproduce"`` (``results.json``: one row per row of Tables 2 and 3 and
    of the horizon comparison, on each plant it ran), ``"horizon"`` (``horizon_study.json``: one row per
    task and horizon), ``"baselines"`` (one row per contender and target, and its overall row with empty
    targets) or ``"adapt"`` (one row per mismatch and learner).  Statistics ``{mean, sd}`` become
    ``<metric>_mean`` and ``<metric>_sd``; counts per outcome ``outcomes_<reason>``.
    """
    if kind == "reproduce":
        rows = _reproduce_rows(doc, doc.get("plant", "table"))
        return rows + (_reproduce_rows(doc["table_plant"], "table") if "table_plant" in doc else [])
    if kind == "baselines":
        rows = []
        for row in doc["rows"]:
            head = {"name": row["name"], "label": row["label"], "policy": row["policy"], "horizon": row["horizon"],
                    "plant": doc["plant"], "config": doc["config"], "seed": doc["seed"],
                    **{f"target_{a}": None for a in doc["axes"]}}
            rows.append({**head, "scope": "overall", **_flat(row["overall"], doc["axes"])})
            rows += [{**head, "scope": "target", **_flat(t, doc["axes"])} for t in row["per_target"]]
        return rows
    if kind in ("horizon", "adapt"):
        return [_flat(row, ()) for row in doc["rows"]]
    raise ValueError(f"unknown summary kind {kind!r}")


def calibration_rows(doc: Mapping[str, Any]) -> list[dict]:
    """One row per action of ``calibrate --json X.json`` (written to ``X.csv``): its identified effect per axis
    (``mu_<axis>``, ``spread_<axis>``, ``ci_low_<axis>``, ``ci_high_<axis>``) and its probe counts."""
    axes = doc["axes"]
    rows = []
    for a, name in enumerate(doc["names"]):
        row: dict = {"action": name}
        for key in ("mu", "spread", "ci_low", "ci_high"):
            values = doc.get(key)
            for d, axis in enumerate(axes):
                row[f"{key}_{axis}"] = None if values is None else values[a][d]
        for key in ("kept", "probes", "timeouts"):
            row[key] = doc[key][a]
        margin = (doc.get("margin_effect") or [None] * len(doc["names"]))[a]
        if isinstance(margin, list):  # one effect per margin key
            row.update({f"margin_effect_{j}": v for j, v in enumerate(margin)})
        else:
            row["margin_effect"] = margin
        rows.append(row)
    return rows
