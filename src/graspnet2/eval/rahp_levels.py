"""Recall at 99 / 95 / 90 % precision and AP per planner and judge: Fig. 6's panel (a), a table.

Rows come from ``evaluate.py`` runs (``report.json``: the analytic check over every returned
grasp) or from an agreement study (``scripts/agreement_study.py``: each planner's top-k grasps
of the same views, judged by the analytic check, its variants and the simulated execution,
:func:`graspnet2.eval.agreement.judge_curves`). :func:`plot_levels` draws one panel per judge;
a panel where no planner reaches a level says so, with the best precision reached.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)

LEVELS = (0.99, 0.95, 0.9)
#: judges' names in figures and tables
JUDGE_TITLES = {
    "labels": "analytic check (labels' settings, RAHP)",
    "sim": "simulated execution (clutter simulator)",
    "pad_3mm_mu_sim": "analytic check, compliant pads + simulator friction",
}


@dataclass(frozen=True)
class LevelRow:
    """One planner under one judge.

    Attributes:
        planner: its name.
        judge: "labels" (RAHP's analytic check), a check variant, or "sim".
        recall: level -> recall at that precision (0 when never reached; None: no labels).
        average_precision: AP.
        grasps: judged grasps; positive: of them judged positive; labels: label grasps counted.
        views: views pooled.
        source: where it came from.
        best_precision_found: the best precision at a threshold where some label is found
            (None: no label is ever found).
    """

    planner: str
    judge: str
    recall: dict[float, float | None]
    average_precision: float | None
    grasps: int
    positive: int
    labels: int
    views: int
    source: str
    best_precision_found: float | None = None


def rows_from_agreement(study_dirs: list[Path]) -> list[LevelRow]:
    """Rows of each planner x judge of the pooled studies (their records.jsonl)."""
    from graspnet2.eval.agreement import judge_curves

    views = []
    for d in study_dirs:
        lines = (Path(d) / "records.jsonl").read_text().splitlines()[1:]
        views += [json.loads(line) for line in lines if line.strip()]
    curves = judge_curves(views, LEVELS)
    rows = []
    for planner, judges in curves.items():
        n_views = len({(v["scene_id"], v["view_index"]) for v in views})
        for judge, m in judges.items():
            rows.append(
                LevelRow(
                    planner=planner,
                    judge=judge,
                    recall={t: m[f"recall_at_p{round(100 * t)}"] for t in LEVELS},
                    average_precision=m["average_precision"],
                    grasps=m["grasps"],
                    positive=m["positive"],
                    labels=m["labels"],
                    views=n_views,
                    source=", ".join(str(d) for d in study_dirs),
                    best_precision_found=m.get("best_precision_found"),
                )
            )
    return rows


def rows_from_reports(paths: list[Path]) -> list[LevelRow]:
    """Rows (judge "labels") of evaluate.py runs: their pooled RAHP metrics."""
    rows = []
    for path in paths:
        report = json.loads(Path(path).read_text())
        rahp = report.get("rahp") or {}
        if not rahp:
            continue
        pooled = next(iter(rahp.values()))
        m = pooled["metrics"]
        planner = report.get("planner") or {}
        curve = pooled.get("curve") or {}
        found = [
            p
            for p, r in zip(curve.get("precision", []), curve.get("recall", []), strict=False)
            if r
        ]
        rows.append(
            LevelRow(
                planner=str(planner.get("name", Path(path).parent.name)),
                judge="labels",
                recall={
                    0.99: m.get("rahp"),
                    0.95: m.get("recall_at_p95"),
                    0.9: m.get("recall_at_p90"),
                },
                average_precision=m.get("average_precision"),
                grasps=int(m.get("num_predictions") or 0),
                positive=int(m.get("num_positive") or 0),
                labels=int(m.get("num_labels") or 0),
                views=int(m.get("num_views") or 0),
                source=str(path),
                best_precision_found=max(found) if found else None,
            )
        )
    return rows


def _pct(value: float | None) -> str:
    return "n/a" if value is None or not np.isfinite(value) else f"{100 * value:.1f} %"


def levels_table(rows: list[LevelRow]) -> str:
    """Markdown: planner, judge, R@99 / R@95 / R@90, AP, positives / grasps, labels, views."""
    lines = [
        "| planner | judge | R@99 % (RAHP) | R@95 % | R@90 % | AP | best precision with a "
        "label found | positive / judged | labels | views |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in sorted(rows, key=lambda r: (r.judge, r.planner)):
        lines.append(
            f"| {r.planner} | {r.judge} | {_pct(r.recall[0.99])} | {_pct(r.recall[0.95])} | "
            f"{_pct(r.recall[0.9])} | {_pct(r.average_precision)} | "
            f"{_pct(r.best_precision_found)} | {r.positive} / {r.grasps} | "
            f"{r.labels} | {r.views} |"
        )
    return "\n".join(lines)


def plot_levels(rows: list[LevelRow], path: str | Path, judges: list[str] | None = None) -> Path:
    """Grouped bars per planner (R@99, R@95, R@90, AP), one panel per judge. A panel whose
    planners all stay at zero recall for a level states it in the panel."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    judges = judges or sorted({r.judge for r in rows}, key=lambda j: (j != "labels", j))
    fig = Figure(figsize=(4.6 * len(judges), 4.6), dpi=120)
    FigureCanvasAgg(fig)
    names = ["R@99 %", "R@95 %", "R@90 %", "AP"]
    for k, judge in enumerate(judges):
        ax = fig.add_subplot(1, len(judges), k + 1)
        group = sorted((r for r in rows if r.judge == judge), key=lambda r: r.planner)
        x = np.arange(len(group))
        width = 0.8 / len(names)
        top = 0.0
        for i, label in enumerate(names):
            values = [
                (r.average_precision if label == "AP" else r.recall[LEVELS[i]]) or 0.0
                for r in group
            ]
            top = max([top, *(100 * v for v in values)])
            bars = ax.bar(x + (i - 1.5) * width, [100 * v for v in values], width, label=label)
            ax.bar_label(bars, fmt="%.1f", fontsize=5, rotation=90, padding=1)
        ax.set_ylim(0, max(2.0, 1.9 * top))
        ax.set_xticks(x, [f"{r.planner}\n{r.positive}/{r.grasps} pos." for r in group], fontsize=7)
        ax.set_ylabel("%")
        ax.set_title(JUDGE_TITLES.get(judge, judge), fontsize=8)
        ax.grid(axis="y", alpha=0.3)
        never = [
            f"{round(100 * t)}"
            for t in LEVELS
            if group and all(not (r.recall[t] or 0) for r in group)
        ]
        if never:
            best = "\n".join(
                f"  {r.planner}: "
                + (
                    "no label found"
                    if r.best_precision_found is None
                    else f"{100 * r.best_precision_found:.0f} %"
                )
                for r in group
            )
            ax.text(
                0.02,
                0.98,
                f"no planner reaches {' / '.join(never)} % precision\nwhere a label grasp is "
                f"found; best precision there:\n{best}",
                transform=ax.transAxes,
                va="top",
                fontsize=6,
                color="darkred",
            )
        if k == 0:
            fig.legend(*ax.get_legend_handles_labels(), loc="lower center", ncol=4, fontsize=7)
    fig.suptitle(
        "Recall of label grasps at high precision: same views, each planner's top-k", fontsize=10
    )
    fig.tight_layout(rect=(0, 0.06, 1, 0.95))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    return path
