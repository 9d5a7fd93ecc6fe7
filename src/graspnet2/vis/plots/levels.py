"""Recall at high precision per planner and judge (the Fig. 6 (a) analogue): the pooled sweep's
recall at 99 / 95 / 90 % precision and AP, beside the readings averaged over views
(``eval.rahp.views``), and recall at 99 % against the grasps kept per view.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from graspnet2.vis.plots.canvas import new_figure, save_figure

#: judges' names in figures
JUDGE_TITLES = {
    "labels": "analytic check (labels' settings, RAHP)",
    "sim": "simulated execution (clutter simulator)",
    "pad_3mm_mu_sim": "analytic check, compliant pads + simulator friction",
}

_NOTE = {"transform": None, "va": "top", "fontsize": 6, "color": "darkred"}


def _v(value: float | None) -> float:
    return 0.0 if value is None or not np.isfinite(value) else float(value)


def _bar_names(levels: Sequence[float]) -> list[str]:
    first = round(100 * levels[0])
    return [
        *(f"pooled R@{round(100 * t)} %" for t in levels),
        "pooled AP",
        f"per-view t (oracle): R@{first} % (± s.e.)",
        f"one t: view-mean R@{first} %",
    ]


def _values(r: Any, levels: Sequence[float]) -> list[float]:
    return [
        *(_v(r.recall.get(t)) for t in levels),
        _v(r.average_precision),
        _v(r.view_recall.get(levels[0])),
        _v(r.mean_recall.get(levels[0])),
    ]


def _notes(group: Sequence[Any], levels: Sequence[float]) -> str:
    """Why a value of the panel is 0 (or equal to another), in words."""
    first = round(100 * levels[0])
    lines = []
    zero = [r for r in group if any(not _v(r.recall.get(t)) for t in levels)]
    if zero:
        lines.append(
            "pooled 0: no threshold over all views reaches the precision\n"
            "where a label is found; best pooled precision there:"
        )
        lines += [
            f"  {r.planner}: "
            + (
                "no label found"
                if r.best_precision_found is None
                else f"{100 * r.best_precision_found:.0f} %"
            )
            for r in zero
        ]
    if any(r.view_recall for r in group):
        if any(not _v(r.mean_recall.get(levels[0])) for r in group):
            lines.append(f"one t: 0 where pooled R@{first} is 0 (the same threshold)")
        flat = all(
            _v(r.view_recall.get(t)) == _v(r.view_recall.get(levels[0]))
            for r in group
            for t in levels
        )
        if flat and len(levels) > 1:
            others = " / ".join(str(round(100 * t)) for t in levels[1:])
            lines.append(f"per-view R@{others} = R@{first}")
            kmax = max((max(r.top_k.get("k") or [0]) for r in group), default=0)
            lowest = min(levels)
            if kmax > 0 and (kmax - 1) / kmax < lowest:
                lines.append(
                    f"  (<= {kmax} grasps per view: a view's precision >= "
                    f"{round(100 * lowest)} %\n  means all its kept grasps are positive)"
                )
        for r in group:
            if not _v(r.view_recall.get(levels[0])):
                lines.append(f"per-view 0 for {r.planner}: in no view are its kept grasps")
                lines.append("  above a found label all positive")
        nonzero = sum(1 for r in group if _v(r.view_recall.get(levels[0])) > 0)
        if nonzero < 2:
            lines.append(f"per-view R@{first}: fewer than two planners above 0")
    return "\n".join(lines)


def plot_levels(
    rows: Sequence[Any],
    path: str | Path,
    levels: Sequence[float],
    judges: list[str] | None = None,
) -> Path:
    """Per judge (a column): grouped bars per planner, the pooled R@99 / R@95 / R@90 and AP,
    then recall at the first level averaged over views under a per-view (oracle) threshold,
    with its standard error, and under one threshold; notes in the panel say why a value is 0.
    Below, where the rows have it, recall at the first level against the grasps kept per view
    (per-view threshold solid, pooled dashed), one line per planner.

    Args:
        rows: ``eval.rahp.levels.LevelRow`` records (planner, judge, recall per level, AP,
            grasps, positive, best_precision_found, view_recall, view_recall_se, mean_recall,
            views_reaching, labelled_views, top_k).
        path: the PNG to write.
        levels: the precision levels of ``rows[*].recall`` (``eval.rahp.levels.LEVELS``).
        judges: the panels, in order (default: "labels" first, then the others by name).
    """
    judges = judges or sorted({r.judge for r in rows}, key=lambda j: (j != "labels", j))
    with_k = any(r.top_k.get("k") for r in rows)
    n_rows = 2 if with_k else 1
    fig = new_figure(figsize=(5.4 * len(judges), 4.9 * n_rows), dpi=120)
    names = _bar_names(levels)
    planners = sorted({r.planner for r in rows})
    colour = {p: f"C{i % 10}" for i, p in enumerate(planners)}
    handles: tuple[list, list] = ([], [])
    for k, judge in enumerate(judges):
        ax = fig.add_subplot(n_rows, len(judges), k + 1)
        group = sorted((r for r in rows if r.judge == judge), key=lambda r: r.planner)
        _plot_level_bars(ax, group, names, levels)
        _label_level_panel(ax, group, levels, judge)
        if k == 0:
            handles = ax.get_legend_handles_labels()
        if with_k:
            cell = (n_rows, len(judges), len(judges) + k + 1)
            _plot_top_k_panel(fig, cell, group, colour, levels, judge)
    _finish_levels_figure(fig, handles, n_rows)
    return save_figure(fig, path)


def _plot_level_bars(
    ax: Any, group: Sequence[Any], names: Sequence[str], levels: Sequence[float]
) -> None:
    """One judge's grouped bars per planner (the per-view one with its s.e.) and the y range."""
    x = np.arange(len(group))
    width = 0.84 / len(names)
    values = np.array([_values(r, levels) for r in group]).reshape(len(group), len(names))
    top = 100 * float(values.max()) if values.size else 0.0
    for i, label in enumerate(names):
        se = None
        if label.startswith("per-view"):
            se = [100 * _v(r.view_recall_se.get(levels[0])) for r in group]
            top = max([top, *(100 * values[:, i] + np.asarray(se))]) if group else top
        bars = ax.bar(
            x + (i - (len(names) - 1) / 2) * width,
            100 * values[:, i],
            width,
            yerr=se,
            capsize=1.5,
            error_kw={"linewidth": 0.6},
            label=label,
        )
        ax.bar_label(bars, fmt="%.1f", fontsize=4.5, rotation=90, padding=1)
    ax.set_ylim(0, max(2.0, 2.2 * top))


def _label_level_panel(ax: Any, group: Sequence[Any], levels: Sequence[float], judge: str) -> None:
    """The bar panel's planner ticks (label counts, views reaching), title, grid and notes."""
    first = round(100 * levels[0])
    ticks = []
    for r in group:
        reach = r.views_reaching.get(levels[0])
        at = "" if reach is None else f"\n{reach}/{r.labelled_views} views at {first} %"
        ticks.append(f"{r.planner}\n{r.positive}/{r.grasps} pos.{at}")
    ax.set_xticks(np.arange(len(group)), ticks, fontsize=6)
    ax.set_ylabel("%")
    ax.set_title(f"(a) {JUDGE_TITLES.get(judge, judge)}", fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    notes = _notes(group, levels)
    if notes:
        ax.text(0.02, 0.98, notes, **{**_NOTE, "transform": ax.transAxes})


def _plot_top_k_panel(
    fig: Any,
    cell: tuple[int, int, int],
    group: Sequence[Any],
    colour: dict[str, str],
    levels: Sequence[float],
    judge: str,
) -> None:
    """The panel below a judge's bars (subplot ``cell``): recall at the first level against k."""
    first = round(100 * levels[0])
    _plot_top_k(fig.add_subplot(*cell), group, colour)
    ax_k = fig.axes[-1]
    ax_k.set_title(
        f"(b) R@{first} % against grasps kept per view: {JUDGE_TITLES.get(judge, judge)}",
        fontsize=7,
    )
    ax_k.set_ylabel(f"R@{first} % (solid: per-view t, oracle; dashed: pooled)", fontsize=6)


def _finish_levels_figure(fig: Any, handles: tuple[list, list], n_rows: int) -> None:
    """The figure's shared legend, its title and the layout."""
    fig.legend(*handles, loc="lower center", ncol=3, fontsize=7)
    fig.suptitle(
        "Recall of label grasps at high precision: same views, each planner's top-k.\n"
        "pooled: one threshold over all views (evaluate.py's RAHP); per-view t: each view's "
        "own threshold (an oracle no robot has), recall averaged over the views with labels",
        fontsize=9,
    )
    fig.tight_layout(rect=(0, 0.1 / n_rows, 1, 0.95 if n_rows == 2 else 0.9))


def _plot_top_k(ax: Any, group: Sequence[Any], colour: dict[str, str]) -> None:
    """Recall at the first level against k, per planner of one judge."""
    top = 0.0
    for r in group:
        ks = r.top_k.get("k") or []
        if not ks:
            continue
        per_view = [100 * _v(v) for v in r.top_k.get("per_view", [])]
        pooled = [100 * _v(v) for v in r.top_k.get("pooled", [])]
        ax.plot(ks, per_view, "o-", color=colour[r.planner], label=r.planner, markersize=3)
        ax.plot(ks, pooled, "s--", color=colour[r.planner], markersize=2, linewidth=0.8)
        top = max([top, *per_view, *pooled])
    flat = [r.planner for r in group if r.top_k.get("k") and not any(map(_v, r.top_k["pooled"]))]
    if flat:
        ax.text(
            0.98,
            0.98,
            f"dashed (pooled) 0 at every k: {', '.join(flat)}",
            **{**_NOTE, "transform": ax.transAxes, "ha": "right"},
        )
    ax.set_xlabel("grasps kept per view (most confident first)", fontsize=7)
    ax.xaxis.get_major_locator().set_params(integer=True)
    ax.set_ylim(0, max(1.0, 1.3 * top))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=6, loc="upper left")
