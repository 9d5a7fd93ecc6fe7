"""Figures of evaluation results: precision-recall curves (RAHP), clutter-removal bars and RAHP /
time against sampled candidates (Fig. 6; recall at high precision per planner and judge is
:mod:`.levels`). The results are eval/'s records, handed over by the pipelines and scripts.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from graspnet2.vis.plots.canvas import new_figure, save_figure


def plot_pr_curves(
    results: Mapping[str, Any], path: str | Path, title: str = "Recall at high precision"
) -> Path:
    """Precision against recall of each planner, its RAHP point marked; a PNG at ``path``.

    ``results``: label -> ``eval.rahp.records.RahpResult`` (its curve, RAHP, threshold, AP).
    """
    fig = new_figure(figsize=(6.0, 4.5), dpi=120)
    ax = fig.add_subplot(1, 1, 1)
    target = None
    for label, result in results.items():
        c = result.curve
        if not len(c.thresholds) or not np.all(np.isfinite(c.recall)):
            continue
        reached = (
            f"RAHP {result.rahp:.3f}"
            if result.threshold is not None
            else f"{100 * result.config.target_precision:g} % never reached"
        )
        (line,) = ax.step(
            c.recall,
            c.precision,
            where="post",
            label=f"{label} (AP {result.average_precision:.3f}, {reached})",
        )
        target = result.config.target_precision
        if result.threshold is not None:
            ax.plot(
                [result.rahp],
                [result.precision_at_rahp],
                "o",
                color=line.get_color(),
                label=f"{label}: RAHP at t = {result.threshold:.3f}",
            )
    if target is not None:
        ax.axhline(target, color="grey", linestyle="--", linewidth=0.8, label="target precision")
    ax.set_xlabel("recall of label grasps")
    ax.set_ylabel("precision (Q_c > 0, collision-free)")
    ax.set_xlim(0.0, 1.0)
    ax.set_ylim(0.0, 1.02)
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="lower left", fontsize=8)
    fig.tight_layout()
    return save_figure(fig, path)


def plot_sampling_curves(runs: Sequence[Any], path: str | Path) -> Path:
    """Paper Fig. 6: (a) RAHP and (b) time per view against the number of sampled candidates,
    one line per sampling planner; planners without sampling (the network) are flat lines.
    ``runs``: ``eval.comparison.RunSummary`` records.
    """
    fig = new_figure(figsize=(10.0, 4.0), dpi=120)
    ax_r, ax_t = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    sampled = sorted({r.num_samples for r in runs if r.num_samples is not None})
    span = (min(sampled), max(sampled)) if sampled else (0, 1)
    for kind in sorted({r.kind for r in runs}):
        group = [r for r in runs if r.kind == kind and r.rahp is not None]
        if not group:
            continue
        if all(r.num_samples is None for r in group):
            r = group[0]
            ax_r.hlines(100 * r.rahp, *span, label=r.name, linestyles="--")
            ax_t.hlines(1e3 * (r.seconds_per_view or np.nan), *span, label=r.name, linestyles="--")
            continue
        group = sorted((r for r in group if r.num_samples is not None), key=lambda r: r.num_samples)
        x = [r.num_samples for r in group]
        ax_r.plot(x, [100 * r.rahp for r in group], "o-", label=kind)
        ax_t.plot(x, [1e3 * (r.seconds_per_view or np.nan) for r in group], "o-", label=kind)
    ax_r.set_xlabel("sampled candidates per view")
    ax_r.set_ylabel("RAHP (%)")
    ax_r.set_title("(a) recall at 99 % precision")
    ax_t.set_xlabel("sampled candidates per view")
    ax_t.set_ylabel("ms per view")
    ax_t.set_title("(b) time per view")
    for ax in (ax_r, ax_t):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    return save_figure(fig, path)


def plot_clutter(summaries: Mapping[str, Any], protocol: str, path: str | Path) -> Path:
    """Bars of success and completion rate per object set, with the spread over seeds.
    ``summaries``: set name -> the plain ``eval.clutter.summary`` summary (rates, their
    spread over seeds ``*_std``, rounds).
    """
    fig = new_figure(figsize=(5.5, 3.8), dpi=120)
    ax = fig.add_subplot(1, 1, 1)
    names = list(summaries)
    x = np.arange(len(names))
    for offset, key, label in (
        (-0.18, "success_rate", "success"),
        (0.18, "completion_rate", "completion"),
    ):
        values = [100 * (summaries[n].get(key) or 0.0) for n in names]
        spread = [100 * (summaries[n].get(f"{key}_std") or 0.0) for n in names]
        bars = ax.bar(x + offset, values, 0.34, yerr=spread, capsize=3, label=label)
        ax.bar_label(bars, fmt="%.1f", fontsize=8)
    ax.set_xticks(x, [f"{n}\n({summaries[n]['rounds']} rounds)" for n in names])
    ax.set_ylim(0, 105)
    ax.set_ylabel("%")
    ax.set_title(f"Clutter removal, protocol {protocol}")
    ax.legend(loc="lower right")
    fig.tight_layout()
    return save_figure(fig, path)
