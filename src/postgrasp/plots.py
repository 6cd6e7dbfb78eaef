"""The paper's figures (Fig. 1 and Fig. 2) from an :class:`~postgrasp.episode.Episode`, and the horizon study's.

matplotlib is imported here only, with the non-interactive Agg backend.
"""

from __future__ import annotations

import io

import numpy as np

from .episode import Episode
from .problem import Config

__all__ = ["episode_figure", "figure_png", "horizon_study_png", "png_bytes", "pyplot"]


def pyplot():
    """matplotlib.pyplot on the non-interactive Agg back-end (imported on first use)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def png_bytes(fig, dpi: float | None = 110) -> bytes:
    """``fig`` as PNG bytes (``dpi=None``: the figure's own); the figure is closed."""
    plt = pyplot()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    plt.close(fig)
    return buf.getvalue()


#: One marker per motor, so that motors with the same references stay visible where their lines overlap.
MARKERS = ("o", "s", "^", "v", "D", "P", "X", "<", ">", "h")


def _pad(ax, values, frac: float = 0.12) -> None:
    """Y limits that hold ``values`` (data, targets, threshold bands) with a margin: nothing on the frame."""
    v = np.concatenate([np.ravel(np.asarray(x, dtype=float)) for x in values])
    v = v[np.isfinite(v)]
    if v.size == 0:
        return
    lo, hi = float(v.min()), float(v.max())
    pad = frac * max(hi - lo, 1.0)
    ax.set_ylim(lo - pad, hi + pad)


def _steps_xlim(ax, last: int) -> None:
    """Steps 0..last with matplotlib's default 5 % margins, the same in every panel."""
    ax.set_xlim(-0.05 * max(last, 1), last + 0.05 * max(last, 1))


def _same_as(motors: np.ndarray, names) -> dict[int, list[str]]:
    """For each motor, the earlier motors whose references are identical over the episode."""
    same: dict[int, list[str]] = {}
    for j in range(motors.shape[1]):
        same[j] = [names[i] for i in range(j) if np.array_equal(motors[:, i], motors[:, j])]
    return same


def _motors_panel(ax, ep: Episode, cfg: Config) -> None:
    """Motor references per decision step, held until the next one (the last one held past the last step)."""
    n = ep.motors.shape[0]
    k = np.append(np.arange(n), n - 0.5)  # one more edge: the last references, held after the last decision
    same = _same_as(ep.motors, cfg.actions.motors)
    groups = {j: [i for i in range(ep.motors.shape[1]) if np.array_equal(ep.motors[:, i], ep.motors[:, j])]
              for j in range(ep.motors.shape[1])}
    for j, name in enumerate(cfg.actions.motors):
        support = j in cfg.grasp.support
        label = name + (" (support)" if support else "") + (f" = {', '.join(same[j])}" if same[j] else "")
        group = groups[j]
        if len(group) > 1:
            # identical references: interleaved dashes, so that every motor's colour shows on the shared line
            dash = 5.0
            ls = (dash * group.index(j), (dash, dash * (len(group) - 1)))
        else:
            ls = "--" if support else "-"
        y = np.append(ep.motors[:, j], ep.motors[-1, j])
        # a marker of its own shape per motor (at each decision step), hollow so that overlaps stay readable
        ax.plot(k, y, drawstyle="steps-post", ls=ls, lw=1.5, marker=MARKERS[j % len(MARKERS)], ms=4.5,
                mfc="none", mew=1.0, markevery=list(range(n)), label=label, color=f"C{j}")
    lo, hi = cfg.motors.lower, cfg.motors.upper
    ax.axhline(lo, color="k", lw=1.2, ls="-")
    ax.axhline(hi, color="k", lw=1.2, ls="-", label=f"range [{lo:g}, {hi:g}]°")
    c = cfg.motors.margin
    ax.axhspan(lo, lo + c, color="r", alpha=0.12, label=f"limit margin {c:g}°")
    ax.axhspan(hi - c, hi, color="r", alpha=0.12)
    span = hi - lo
    ax.set_ylim(lo - 0.05 * span, hi + 0.05 * span)
    _steps_xlim(ax, n - 1)
    ax.set_xlabel("decision step k")
    ax.set_ylabel("motor reference (°)")
    # below the axes: the legend never hides a line or a tick
    ax.legend(fontsize=7, ncol=3, loc="upper center", bbox_to_anchor=(0.5, -0.2), frameon=False)


def _error_panel(ax, ep: Episode, label: str) -> None:
    k = np.arange(ep.poses.shape[0])
    ax.plot(k, ep.errors, marker="o", ms=3, color="C3")
    ax.axhline(ep.threshold, color="k", ls="--", lw=1, label=f"threshold {ep.threshold:g}°")
    ax.set_xlabel("decision step k")
    ax.set_ylabel(label)
    finite = ep.errors[np.isfinite(ep.errors)]
    ax.set_ylim(0, 1.08 * max(float(finite.max()) if finite.size else 1.0, ep.threshold))
    ax.legend(fontsize=8)


def action_label(cfg: Config, a: int) -> str:
    """``a9: +index −middle``: an action's name and the motors its σ row moves (by ±δ)."""
    row = cfg.actions.sigma[a]
    moves = [f"{'+' if v > 0 else '−'}{'' if abs(v) == 1 else f'{abs(v):g}·'}{m}"
             for v, m in zip(row, cfg.actions.motors) if v != 0]
    return f"{cfg.actions.names[a]}: {' '.join(moves) or 'hold'}"


def _actions_panel(ax, ep: Episode, cfg: Config) -> None:
    """The selected action of each step, held from step k to k + 1; ticks name each action's σ."""
    ka = np.arange(ep.steps + 1)
    if ep.steps:
        ax.stairs(ep.actions, ka, baseline=None, color="C2", lw=1.5)
        ax.plot(ka[:-1], ep.actions, "o", ms=4, color="C2")
    A = cfg.actions.n_actions
    ax.set_yticks(range(A))
    ax.set_yticklabels([action_label(cfg, a) for a in range(A)], fontsize=7)
    ax.set_ylim(-0.6, A - 0.4)
    _steps_xlim(ax, ep.steps)
    ax.set_xlabel("decision step k")
    ax.set_ylabel(f"selected action (σ: motors moved by ±δ = {cfg.actions.step:g}°)", fontsize=9)
    ax.grid(axis="y", alpha=0.3)


def _servo_panels(axes, servos: dict) -> None:
    """(E) commanded vs measured servo positions, (F) servo currents, per observation (colours as in the motors panel)."""
    e, f = axes
    k = servos["k"]
    currents = servos.get("currents")
    for j, name in enumerate(servos["motors"]):
        colour, marker = f"C{j}", MARKERS[j % len(MARKERS)]
        e.plot(k, servos["commanded"][:, j], drawstyle="steps-post", lw=1.2, color=colour, marker=marker, ms=4.5,
               mfc="none", markevery=[], label=name)
        e.plot(k, servos["measured"][:, j], ls="none", marker=marker, ms=4.5, mfc="none", mec=colour)
        if currents is not None:
            f.plot(k, currents[:, j], marker=marker, ms=4, mfc="none", lw=1, color=colour, label=name)
    e.set_xlabel("decision step k")
    e.set_ylabel("servo position (°)")
    e.set_title("(E) Servo positions: commanded (lines), measured (markers)", fontsize=10)
    e.legend(fontsize=7, ncol=3, loc="upper center", bbox_to_anchor=(0.5, -0.2), frameon=False)
    f.set_xlabel("decision step k")
    f.set_ylabel("servo current (mA)")
    f.set_title("(F) Servo currents" + ("" if currents is not None else ": not logged"), fontsize=10)
    if currents is not None:
        f.legend(fontsize=7, ncol=3, loc="upper center", bbox_to_anchor=(0.5, -0.2), frameon=False)


def episode_figure(ep: Episode, cfg: Config, title: str | None = None, servos: dict | None = None):
    """A four-panel figure of one episode, laid out as the paper's Fig. 1 (D = 1) or Fig. 2 (D ≥ 2).

    ``servos`` (from a hardware log: ``k``, ``commanded``, ``measured``, ``currents``, ``motors``) adds
    a third row: commanded vs measured servo positions, and servo currents.
    """
    plt = pyplot()
    rows = 3 if servos is not None else 2
    fig, axes = plt.subplots(rows, 2, figsize=(11, 4.4 * rows), layout="constrained")
    (a, b), (c, d) = axes[0], axes[1]
    k = np.arange(ep.poses.shape[0])
    axes_names = cfg.effects.axes
    if ep.poses.shape[1] == 1:
        a.plot(k, ep.poses[:, 0], marker="o", ms=3, label="tilt")
        a.axhline(ep.target[0], color="k", ls="--", lw=1, label=f"target {ep.target[0]:g}°")
        a.axhspan(ep.target[0] - ep.threshold, ep.target[0] + ep.threshold, color="g", alpha=0.12,
                  label=f"± threshold {ep.threshold:g}°")
        _pad(a, [ep.poses[:, 0], ep.target[0] - ep.threshold, ep.target[0] + ep.threshold])
        a.set_xlabel("decision step k")
        a.set_ylabel("object tilt angle (°)")
        a.legend(fontsize=8, loc="best")
        a.set_title("(A) Object tilt angle", fontsize=10)
        _error_panel(b, ep, "pose error |s_d − s_k| (°)")
        b.set_title("(B) Pose error", fontsize=10)
        _motors_panel(c, ep, cfg)
        c.set_title("(C) Motor reference angles", fontsize=10)
        _actions_panel(d, ep, cfg)
        d.set_title("(D) Selected action sequence", fontsize=10)
    else:
        for i in range(ep.poses.shape[1]):
            line = a.plot(k, ep.poses[:, i], marker="o", ms=3, label=axes_names[i])[0]
            a.axhline(ep.target[i], color=line.get_color(), ls="--", lw=1, label=f"target {axes_names[i]} {ep.target[i]:g}°")
        _pad(a, [ep.poses, ep.target])
        a.set_xlabel("decision step k")
        a.set_ylabel("pose angle (°)")
        a.legend(fontsize=8, loc="best")
        a.set_title("(A) Pose angles", fontsize=10)
        b.plot(ep.poses[:, 0], ep.poses[:, 1], marker="o", ms=3, color="C0", label="trajectory")
        b.plot(*ep.poses[0, :2], "s", color="k", label="start")
        b.plot(*ep.target[:2], "*", ms=14, color="C3", label="target")
        circle = plt.Circle(tuple(ep.target[:2]), ep.threshold, color="C3", fill=False, ls="--",
                            label=f"threshold {ep.threshold:g}°")
        b.add_patch(circle)
        b.set_aspect("equal", adjustable="datalim")
        b.set_xlabel(f"{axes_names[0]} angle (°)")
        b.set_ylabel(f"{axes_names[1]} angle (°)")
        b.legend(fontsize=8, loc="best")
        b.set_title(f"(B) Pose trajectory in the {axes_names[0]}–{axes_names[1]} plane", fontsize=10)
        _error_panel(c, ep, "pose error norm ‖s_d − s_k‖ (°)")
        c.set_title("(C) Pose error norm", fontsize=10)
        _motors_panel(d, ep, cfg)
        d.set_title("(D) Motor reference angles", fontsize=10)
    if servos is not None:
        _servo_panels(axes[2], servos)
    for ax in axes.flat:
        ax.grid(alpha=0.3)
    if title:
        fig.suptitle(title, fontsize=11)
    return fig


def figure_png(ep: Episode, cfg: Config, title: str | None = None, servos: dict | None = None) -> bytes:
    """The episode figure as PNG bytes (written by the caller, all at once)."""
    return png_bytes(episode_figure(ep, cfg, title, servos))


def horizon_study_png(doc: dict) -> bytes:
    """Switches, steps and decision latency against the horizon, both tasks (PNG bytes).

    ``doc`` is the horizon study's document (:func:`postgrasp.studies.horizon_summary`).  Switches and
    steps are plotted from zero, so that a difference is shown at its true size; error bars are ± one
    standard deviation across repeats (none with one repeat).
    """
    plt = pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(13, 4.3), layout="constrained")
    r = int(doc.get("repeats", 1))
    bars = f"mean ± sd across {r} repeats" if r > 1 else "one repeat: no error bars"
    for task, marker, color in (("tilt", "o", "C0"), ("2d", "s", "C1")):
        rows = [row for row in doc["rows"] if row["task"] == task]
        H = [row["horizon"] for row in rows]
        for ax, key, label in ((axes[0], "switches", "action switches per trial"), (axes[1], "steps", "steps to threshold")):
            mean = np.array([row[key]["mean"] for row in rows])
            sd = np.array([row[key]["sd"] for row in rows])
            ax.errorbar(H, mean, yerr=sd if r > 1 else None, marker=marker, color=color, capsize=3,
                        label=f"{task} task" + (" (± sd)" if r > 1 else ""))
            ax.set_ylabel(label)
        if rows and "latency_ms" in rows[0]:
            axes[2].plot(H, [row["latency_ms"]["median"] for row in rows], marker=marker, color=color,
                         label=f"{task}: median")
            axes[2].plot(H, [row["latency_ms"]["p99"] for row in rows], marker=marker, color=color, ls="--",
                         label=f"{task}: p99")
    for ax in axes[:2]:
        top = max((line.get_ydata().max() for line in ax.get_lines() if len(line.get_ydata())), default=1.0)
        ax.set_ylim(0, 1.4 * top)  # from zero: no zoom that makes a 0.01-step difference look large
    axes[2].set_yscale("log")
    axes[2].set_ylabel("decision latency (ms, log scale)")
    for ax in axes:
        ax.set_xlabel("prediction horizon H")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper left" if ax is axes[2] else "upper right", ncol=1 if ax is axes[2] else 2)
    axes[0].set_title("(A) Switching", fontsize=10)
    axes[1].set_title("(B) Adjustment steps (a failure counts its step limit)", fontsize=10)
    axes[2].set_title("(C) Decision latency (one decision at a time, one core)", fontsize=10)
    fig.suptitle(f"Horizon study: the paper's protocol at each horizon, {doc.get('episodes', '?')} episodes "
                 f"({doc.get('trials', '?')} trials per target); {bars}", fontsize=11)
    return png_bytes(fig)


def adapt_study_png(doc: dict) -> bytes:
    """Success and steps per mismatch and learner (PNG bytes); ``doc`` from :func:`postgrasp.adapt_study.adapt_summary`."""
    plt = pyplot()
    mismatches = list(dict.fromkeys(row["mismatch"] for row in doc["rows"]))
    learners = list(dict.fromkeys(row["learner"] for row in doc["rows"]))
    by = {(row["mismatch"], row["learner"]): row for row in doc["rows"]}
    fig, axes = plt.subplots(1, 2, figsize=(13, 4.2))
    width = 0.8 / len(learners)
    x = np.arange(len(mismatches))
    for i, learner in enumerate(learners):
        for ax, key, scale in ((axes[0], "success", 100.0), (axes[1], "steps", 1.0)):
            vals = [scale * by[(m, learner)][key]["mean"] if (m, learner) in by else np.nan for m in mismatches]
            sds = [scale * by[(m, learner)][key]["sd"] if (m, learner) in by else 0.0 for m in mismatches]
            ax.bar(x + (i - (len(learners) - 1) / 2) * width, vals, width, yerr=sds, capsize=2,
                   label=learner, color=f"C{i}")
    axes[0].set_ylabel("episodes converged (%)")
    axes[0].set_ylim(0, 105)
    axes[1].set_ylabel("steps per episode")
    axes[1].set_ylim(0, None)
    for ax in axes:
        ax.set_xticks(x)
        ax.set_xticklabels(mismatches, rotation=25, ha="right", fontsize=8)
        ax.grid(axis="y", alpha=0.3)
    axes[0].set_title("(A) Convergence by mismatch of the planner's table", fontsize=10)
    axes[1].set_title("(B) Adjustment steps (a failure counts its step limit)", fontsize=10)
    handles, labels = axes[1].get_legend_handles_labels()
    fig.legend(handles, labels, fontsize=8, title="learner", title_fontsize=8, ncol=len(learners),
               loc="lower center", frameon=False)
    note = "error bars: sd across repeats" if doc["repeats"] > 1 else "one repeat"
    fig.suptitle(f"Online adaptation of the effect table: Table 1 as prior, the plant's truth differs ({note})",
                 fontsize=10)
    fig.tight_layout(rect=(0, 0.1, 1, 1))
    return png_bytes(fig)
