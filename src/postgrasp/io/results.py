"""Result tables: Markdown next to the paper's values (and of the horizon study), and JSON."""

from __future__ import annotations

import json
from typing import Any

from ..experiments import TABLE_METRICS
from ..presets import PAPER_SWITCHES, PAPER_TABLE2, PAPER_TABLE3

__all__ = ["table2_markdown", "table3_markdown", "horizon_markdown", "horizon_study_markdown", "to_json"]

_HEAD = "| Target (°) | Final error (°) | Average error (°) | Steps | Action energy | Success |"
_RULE = "|---|---|---|---|---|---|"


def _cell(stat: dict, repeats: int, paper: float | None, digits: int = 2) -> str:
    text = f"{stat['mean']:.{digits}f}"
    if repeats > 1:
        text += f" ± {stat['sd']:.{digits}f}"
    if paper is not None:
        text += f" ({paper:.2f})"
    return text


def _target(t: list[float]) -> str:
    if len(t) == 1:
        return f"{t[0]:g}"
    return "[" + ", ".join(f"{v:g}" for v in t) + "]"


def _table(rows: list[dict], paper: dict, repeats: int, title: str) -> str:
    lines = [title, "", _HEAD, _RULE]
    for row in rows:
        ref = paper.get(tuple(float(v) for v in row["target"]))
        cells = [_cell(row[m], repeats, ref[i] if ref else None) for i, m in enumerate(TABLE_METRICS)]
        succ = f"{100 * row['success_rate']['mean']:.0f} %"
        lines.append(f"| {_target(row['target'])} | " + " | ".join(cells) + f" | {succ} |")
    return "\n".join(lines) + "\n"


def _note(doc: dict) -> str:
    r = doc["repeats"]
    spread = f"mean ± sd across {r} repeats" if r > 1 else "one run"
    return (
        f"\n{doc['trials']} trials per target, {spread}, seed {doc['seed']}; the paper's value in parentheses.\n"
    )


def table2_markdown(doc: dict) -> str:
    """Table 2 (single-axis) as Markdown."""
    return _table(doc["single_axis"], PAPER_TABLE2, doc["repeats"], "Table 2. Single-axis pose adjustment") + _note(doc)


def table3_markdown(doc: dict) -> str:
    """Table 3 (2-D) as Markdown."""
    return _table(doc["two_dim"], PAPER_TABLE3, doc["repeats"], "Table 3. Two-dimensional pose adjustment") + _note(doc)


def horizon_markdown(doc: dict) -> str:
    """The H = 1 vs H = 3 comparison (2-D task) as Markdown."""
    r = doc["repeats"]
    lines = [
        "Horizon comparison, 2-D task (mean over all targets and trials)",
        "",
        "| H | Switches | Final error (°) | Average error (°) | Steps | Action energy | Success |",
        "|---|---|---|---|---|---|---|",
    ]
    for row in doc["horizon_comparison"]:
        h = row["horizon"]
        cells = [_cell(row["switches"], r, PAPER_SWITCHES.get(h))]
        cells += [_cell(row[m], r, None) for m in TABLE_METRICS]
        lines.append(
            f"| {h} | " + " | ".join(cells) + f" | {100 * row['success_rate']['mean']:.0f} % |"
        )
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
