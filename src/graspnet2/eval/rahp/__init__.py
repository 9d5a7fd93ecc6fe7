"""Recall at high precision (RAHP, paper VI.A) of a grasp planner on labelled test views.

The modules, in the order a view goes through them: :mod:`.loop` (the evaluation loop: planner
input, one view, the split, resumable JSONL records), :mod:`.matching` (the settings and the
matching of checked predictions to label grasps), :mod:`.records` (a view's record and the
pooled result), :mod:`.pr_curve` (the pooled precision-recall sweep), :mod:`.views` (the
readings averaged over views) and :mod:`.levels` (recall at several precision levels, per
judge, for reports and figures). Other packages import the names below from here.
"""

from graspnet2.eval.rahp.levels import (
    LEVELS,
    LevelRow,
    levels_table,
    rows_from_agreement,
    rows_from_reports,
)
from graspnet2.eval.rahp.loop import evaluate_rahp, evaluate_view, iter_split, planner_input
from graspnet2.eval.rahp.matching import LabelGrasps, RahpConfig, match_labels, observed_points
from graspnet2.eval.rahp.pr_curve import PrCurve, pr_curve
from graspnet2.eval.rahp.records import RahpResult, ViewRecord
from graspnet2.eval.rahp.views import ViewPredictions, per_view_recall, top_k_curve, view_metrics

__all__ = [
    "LEVELS",
    "LabelGrasps",
    "LevelRow",
    "PrCurve",
    "RahpConfig",
    "RahpResult",
    "ViewPredictions",
    "ViewRecord",
    "evaluate_rahp",
    "evaluate_view",
    "iter_split",
    "levels_table",
    "match_labels",
    "observed_points",
    "per_view_recall",
    "planner_input",
    "pr_curve",
    "rows_from_agreement",
    "rows_from_reports",
    "top_k_curve",
    "view_metrics",
]
