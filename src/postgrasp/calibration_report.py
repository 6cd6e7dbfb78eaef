"""The report of an identification (:class:`~postgrasp.calibration.CalibrationResult`): Markdown and JSON-ready data.

The result's ``markdown`` and ``as_dict`` methods call these; ``res`` is always a
:class:`~postgrasp.calibration.CalibrationResult` (not imported here: that
module imports this one).
"""

from __future__ import annotations

import numpy as np

__all__ = ["as_dict", "markdown", "interval"]


def as_dict(res) -> dict:
    """Plain data (JSON-ready): the table, its spread, the counts and the margin effects."""
    return {
        "axes": list(res.axes),
        "names": list(res.names),
        "starts": res.starts,
        "mu": np.round(res.mu, 4).tolist(),
        "spread": np.round(res.spread, 4).tolist(),
        "ci_low": _jsonable(res.ci_low),
        "ci_high": _jsonable(res.ci_high),
        "kept": res.kept.tolist(),
        "probes": res.probes.tolist(),
        "timeouts": res.timeouts.tolist(),
        "margin_effect": _jsonable(res.margin_effect),
        "seconds": round(res.seconds, 3),
    }


def markdown(res, reference: np.ndarray | None = None, reference_name: str = "Table 1") -> str:
    """The table as Markdown, optionally next to a reference table (e.g. the paper's)."""
    head = ["action"] + [f"{a} (median ± spread)" for a in res.axes] + [f"{a} 95 % CI" for a in res.axes]
    if reference is not None:
        head += [f"{a} ({reference_name})" for a in res.axes]
    head += ["grasp kept"]
    show_margin = res.margin_effect.ndim == 1 and np.any(np.isfinite(res.margin_effect))
    if show_margin:
        head += ["Δ margin"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for a, name in enumerate(res.names):
        row = [name] + [f"{res.mu[a, d]:+.3f} ± {res.spread[a, d]:.3f}" for d in range(len(res.axes))]
        row += [interval(res, a, d) for d in range(len(res.axes))]
        if reference is not None:
            row += [f"{reference[a, d]:+.1f}" for d in range(len(res.axes))]
        row += [f"{res.kept[a]}/{res.probes[a]}"]
        if show_margin:
            row += [f"{res.margin_effect[a]:+.3f}"]
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"


def interval(res, a: int, d: int) -> str:
    """Entry (a, d)'s confidence interval as text (``—`` for too few samples)."""
    lo, hi = res.ci_low[a, d], res.ci_high[a, d]
    return "—" if not (np.isfinite(lo) and np.isfinite(hi)) else f"[{lo:+.3f}, {hi:+.3f}]"


def _jsonable(arr: np.ndarray):
    """Rounded lists with None for NaN (JSON-ready)."""
    if arr.ndim > 1:
        return [_jsonable(row) for row in arr]
    return [None if not np.isfinite(v) else round(float(v), 4) for v in arr]
