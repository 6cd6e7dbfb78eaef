"""Result tables: Markdown next to the paper's values (and of the horizon study), and JSON."""

from __future__ import annotations

import json
from typing import Any

from ..experiments import TABLE_METRICS
from ..presets import PAPER_SWITCHES, PAPER_TABLE2, PAPER_TABLE3

__all__ = ["table2_markdown", "table3_markdown", "horizon_markdown", "horizon_study_markdown", "to_json"]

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
