"""Recall at 99 / 95 / 90 % precision and AP per planner and judge: Fig. 6's panel (a), a table.

Rows come from ``evaluate.py`` runs (``report.json``: the analytic check over every returned
grasp) or from an agreement study (``scripts/agreement_study.py``: each planner's top-k grasps
of the same views, judged by the analytic check, its variants and the simulated execution,
:func:`graspnet2.eval.agreement.judge_curves`). The figure of these rows, one panel per judge, is
:func:`graspnet2.vis.plots.plot_levels`.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

log = logging.getLogger(__name__)

LEVELS = (0.99, 0.95, 0.9)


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
        view_recall: level -> recall averaged over the views with labels, each at its own
            threshold (an oracle choice, :mod:`graspnet2.eval.rahp.views`).
        view_recall_se: level -> the standard error of ``view_recall`` over the views.
        views_reaching: level -> views with a label found at that precision, own threshold.
        mean_recall: level -> recall averaged over views at one threshold (pooled precision).
        view_average_precision: each view's AP, averaged.
        labelled_views: views with labels (the averages' denominator).
        top_k: recall at 99 % against the grasps kept per view: {"k": [...], "per_view":
            [...], "mean": [...], "pooled": [...]} (empty: not recorded).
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
    view_recall: dict[float, float | None] = field(default_factory=dict)
    view_recall_se: dict[float, float | None] = field(default_factory=dict)
    views_reaching: dict[float, int | None] = field(default_factory=dict)
    mean_recall: dict[float, float | None] = field(default_factory=dict)
    view_average_precision: float | None = None
    labelled_views: int | None = None
    top_k: dict[str, list] = field(default_factory=dict)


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
                    **_view_fields(m),
                    top_k=m.get("top_k") or {},
                )
            )
    return rows


def _view_fields(m: dict[str, Any]) -> dict[str, Any]:
    """The view-averaged fields of a row from flat metrics (``view_recall_at_p99``, ...)."""
    return {
        "view_recall": {t: m.get(f"view_recall_at_p{round(100 * t)}") for t in LEVELS},
        "view_recall_se": {t: m.get(f"view_recall_se_at_p{round(100 * t)}") for t in LEVELS},
        "views_reaching": {t: m.get(f"views_reaching_p{round(100 * t)}") for t in LEVELS},
        "mean_recall": {t: m.get(f"mean_recall_at_p{round(100 * t)}") for t in LEVELS},
        "view_average_precision": m.get("view_average_precision"),
        "labelled_views": None if m.get("labelled_views") is None else int(m["labelled_views"]),
    }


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
                **_view_fields(m),
                top_k=pooled.get("top_k") or {},
            )
        )
    return rows


def _pct(value: float | None) -> str:
    return "n/a" if value is None or not np.isfinite(value) else f"{100 * value:.1f} %"


def _pm(value: float | None, se: float | None) -> str:
    if value is None or not np.isfinite(value):
        return "n/a"
    if se is None or not np.isfinite(se):
        return _pct(value)
    return f"{100 * value:.1f} ± {100 * se:.1f} %"


def levels_table(rows: list[LevelRow]) -> str:
    """Markdown: planner, judge, pooled R@99 / R@95 / R@90 and AP, the view-averaged readings
    (per-view threshold: R@99 with its standard error, R@95 / R@90, the views reaching 99 %,
    AP; one threshold: R@99), positives / grasps, labels, views.
    """
    lines = [
        "| planner | judge | R@99 % (RAHP) | R@95 % | R@90 % | AP | best precision with a "
        "label found | per-view t: R@99 % ± s.e. | per-view t: R@95 / R@90 % | views with a "
        "label at 99 % | per-view AP | one t: view-mean R@99 % | positive / judged | labels | "
        "views |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in sorted(rows, key=lambda r: (r.judge, r.planner)):
        reaching = r.views_reaching.get(0.99)
        reach = "n/a" if reaching is None else f"{reaching} / {r.labelled_views}"
        lines.append(
            f"| {r.planner} | {r.judge} | {_pct(r.recall[0.99])} | {_pct(r.recall[0.95])} | "
            f"{_pct(r.recall[0.9])} | {_pct(r.average_precision)} | "
            f"{_pct(r.best_precision_found)} | "
            f"{_pm(r.view_recall.get(0.99), r.view_recall_se.get(0.99))} | "
            f"{_pct(r.view_recall.get(0.95))} / {_pct(r.view_recall.get(0.9))} | {reach} | "
            f"{_pct(r.view_average_precision)} | {_pct(r.mean_recall.get(0.99))} | "
            f"{r.positive} / {r.grasps} | {r.labels} | {r.views} |"
        )
    return "\n".join(lines)
