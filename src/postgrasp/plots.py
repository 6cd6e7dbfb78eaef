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


def _motors_panel(ax, ep: Episode, cfg: Config) -> None:
    k = np.arange(ep.motors.shape[0])
    for j, name in enumerate(cfg.actions.motors):
        support = j in cfg.grasp.support
        ax.plot(k, ep.motors[:, j], marker=".", ms=3, label=name + (" (support)" if support else ""),
                drawstyle="steps-post", ls="--" if support else "-")
    lo, hi = cfg.motors.lower, cfg.motors.upper
    ax.axhline(lo, color="k", lw=1.2, ls="-")
    ax.axhline(hi, color="k", lw=1.2, ls="-", label="limits")
    c = cfg.motors.margin
    ax.axhspan(lo, lo + c, color="r", alpha=0.12, label=f"limit margin ({c:g}°)")
    ax.axhspan(hi - c, hi, color="r", alpha=0.12)
    ax.set_ylim(lo - 5, hi + 0.3 * (hi - lo))
    ax.set_xlabel("decision step k")
    ax.set_ylabel("motor reference (°)")
    ax.legend(fontsize=7, ncol=4, loc="upper center")


def _error_panel(ax, ep: Episode, label: str) -> None:
    k = np.arange(ep.poses.shape[0])
    ax.plot(k, ep.errors, marker="o", ms=3, color="C3")
    ax.axhline(ep.threshold, color="k", ls="--", lw=1, label=f"threshold {ep.threshold:g}°")
    ax.set_xlabel("decision step k")
    ax.set_ylabel(label)
    ax.set_ylim(bottom=0)
    ax.legend(fontsize=8)


def episode_figure(ep: Episode, cfg: Config, title: str | None = None):
    """A four-panel figure of one episode, laid out as the paper's Fig. 1 (D = 1) or Fig. 2 (D ≥ 2)."""
    plt = pyplot()
    fig, axes = plt.subplots(2, 2, figsize=(10, 7.5))
    (a, b), (c, d) = axes
    k = np.arange(ep.poses.shape[0])
    axes_names = cfg.effects.axes
    if ep.poses.shape[1] == 1:
        a.plot(k, ep.poses[:, 0], marker="o", ms=3, label="tilt")
        a.axhline(ep.target[0], color="k", ls="--", lw=1, label=f"target {ep.target[0]:g}°")
        a.axhspan(ep.target[0] - ep.threshold, ep.target[0] + ep.threshold, color="g", alpha=0.12,
                  label=f"± threshold {ep.threshold:g}°")
        a.set_xlabel("decision step k")
        a.set_ylabel("object tilt angle (°)")
        a.legend(fontsize=8)
        a.set_title("(A) Object tilt angle", fontsize=10)
        _error_panel(b, ep, "pose error |s_d − s_k| (°)")
        b.set_title("(B) Pose error", fontsize=10)
        _motors_panel(c, ep, cfg)
        c.set_title("(C) Motor reference angles", fontsize=10)
        ka = np.arange(ep.steps)
        d.step(ka, ep.actions, where="post", color="C2")
        d.plot(ka, ep.actions, "o", ms=4, color="C2")
        d.set_yticks(range(cfg.actions.n_actions))
        d.set_yticklabels(cfg.actions.names, fontsize=7)
        d.set_ylim(-0.5, cfg.actions.n_actions - 0.5)
        d.set_xlabel("decision step k")
        d.set_ylabel("selected action")
        d.grid(axis="y", alpha=0.3)
        d.set_title("(D) Selected action sequence", fontsize=10)
    else:
        for i in range(ep.poses.shape[1]):
            line = a.plot(k, ep.poses[:, i], marker="o", ms=3, label=axes_names[i])[0]
            a.axhline(ep.target[i], color=line.get_color(), ls="--", lw=1, label=f"target {axes_names[i]} {ep.target[i]:g}°")
        a.set_xlabel("decision step k")
        a.set_ylabel("pose angle (°)")
        a.legend(fontsize=8)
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
        b.legend(fontsize=8)
        b.set_title(f"(B) Pose trajectory in the {axes_names[0]}–{axes_names[1]} plane", fontsize=10)
        _error_panel(c, ep, "pose error norm ‖s_d − s_k‖ (°)")
        c.set_title("(C) Pose error norm", fontsize=10)
        _motors_panel(d, ep, cfg)
        d.set_title("(D) Motor reference angles", fontsize=10)
    for ax in axes.flat:
        ax.grid(alpha=0.3)
    if title:
        fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    return fig


def figure_png(ep: Episode, cfg: Config, title: str | None = None) -> bytes:
    """The episode figure as PNG bytes (written by the caller, all at once)."""
    return png_bytes(episode_figure(ep, cfg, title))


def horizon_study_png(doc: dict) -> bytes:
    """Switches, steps and decision latency against the horizon, both tasks (PNG bytes).

    ``doc`` is the horizon study's document (:func:`postgrasp.studies.horizon_summary`).
    """
    plt = pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    for task, marker, color in (("tilt", "o", "C0"), ("2d", "s", "C1")):
        rows = [row for row in doc["rows"] if row["task"] == task]
        H = [row["horizon"] for row in rows]
        for ax, key, label in ((axes[0], "switches", "action switches per trial"), (axes[1], "steps", "steps to threshold")):
            mean = np.array([row[key]["mean"] for row in rows])
            sd = np.array([row[key]["sd"] for row in rows])
            ax.errorbar(H, mean, yerr=sd, marker=marker, color=color, capsize=3, label=f"{task} task")
            ax.set_ylabel(label)
        if rows and "latency_ms" in rows[0]:
            axes[2].plot(H, [row["latency_ms"]["median"] for row in rows], marker=marker, color=color,
                         label=f"{task}: median")
            axes[2].plot(H, [row["latency_ms"]["p99"] for row in rows], marker=marker, color=color, ls="--",
                         label=f"{task}: p99")
    axes[2].set_yscale("log")
    axes[2].set_ylabel("decision latency (ms)")
    for ax in axes:
        ax.set_xlabel("prediction horizon H")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    axes[0].set_title("(A) Switching", fontsize=10)
    axes[1].set_title("(B) Adjustment steps", fontsize=10)
    axes[2].set_title("(C) Decision latency (one core)", fontsize=10)
    fig.tight_layout()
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
    axes[1].set_ylabel("steps per episode (a failure counts its step limit)")
    axes[1].set_ylim(0, None)
    for ax in axes:
        ax.set_xticks(x)
        ax.set_xticklabels(mismatches, rotation=25, ha="right", fontsize=8)
        ax.grid(axis="y", alpha=0.3)
    axes[0].set_title("(A) Convergence by mismatch of the planner's table", fontsize=10)
    axes[1].set_title("(B) Adjustment steps", fontsize=10)
    handles, labels = axes[1].get_legend_handles_labels()
    fig.legend(handles, labels, fontsize=8, title="learner", title_fontsize=8, ncol=len(learners),
               loc="lower center", frameon=False)
    note = "error bars: sd across repeats" if doc["repeats"] > 1 else "one repeat"
    fig.suptitle(f"Online adaptation of the effect table: Table 1 as prior, the plant's truth differs ({note})",
                 fontsize=10)
    fig.tight_layout(rect=(0, 0.1, 1, 1))
    return png_bytes(fig)
