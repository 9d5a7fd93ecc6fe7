"""RAHP averaged over views (eval.rahp.views) beside the pooled sweep: hand-built views with
known answers, the agreement study's and evaluate.py's reports of them, and their figure."""

from __future__ import annotations

import json

import numpy as np
import pytest

from graspnet2.eval.agreement import judge_curves
from graspnet2.eval.errors import EvaluationError
from graspnet2.eval.judges.analytic import Outcome
from graspnet2.eval.rahp import (
    LEVELS,
    RahpConfig,
    RahpResult,
    ViewRecord,
    levels_table,
    rows_from_agreement,
    rows_from_reports,
)
from graspnet2.eval.rahp.views import (
    ViewPredictions,
    first_k_precision,
    global_threshold_recall,
    per_view_average_precision,
    per_view_reaching,
    per_view_recall,
    per_view_standard_error,
    pooled_recall,
    top_k_curve,
    view_metrics,
)
from graspnet2.vis.plots import plot_levels

NO = -np.inf


def _views() -> list[ViewPredictions]:
    """Pooled 0, averaged 0.5: view C's only grasp, the most confident of all, fails (its
    label is never found); A finds 1 of 2 labels at its own t = 0.9, B 1 of 1 at t = 0.3."""
    return [
        ViewPredictions.of([0.9, 0.8], [True, False], [0.9, NO]),  # A
        ViewPredictions.of([0.3, 0.2], [True, False], [0.3]),  # B
        ViewPredictions.of([0.99], [False], [NO]),  # C
    ]


def test_top5_precision_reads_the_planners_order_not_the_confidence() -> None:
    # the planner ranked a less confident grasp first: its first 2 are judged as it ranked them
    ranked = ViewPredictions.of([0.2, 0.9, 0.8], [True, False, True], [0.2])
    assert first_k_precision([ranked], 1) == 1.0
    assert first_k_precision([ranked], 2) == pytest.approx(0.5)
    assert ranked.top_k(1).positive.tolist() == [False]  # by confidence: the other one
    # averaged over views with a grasp (A 1/2, B 1/2, C 0); a view without grasps is left out
    views = [*_views(), ViewPredictions.of([], [], [0.5])]
    assert first_k_precision(views, 5) == pytest.approx((0.5 + 0.5 + 0.0) / 3)
    assert view_metrics(views)["top5_precision"] == pytest.approx(1 / 3)
    assert first_k_precision([ViewPredictions.of([], [], [])]) is None
    with pytest.raises(EvaluationError, match="k must be"):
        first_k_precision(views, 0)


def test_pooled_zero_but_the_per_view_thresholds_find_labels() -> None:
    views = _views()
    assert pooled_recall(views, 0.99) == 0.0
    assert per_view_recall(views, 0.99) == pytest.approx((0.5 + 1.0 + 0.0) / 3)
    assert per_view_reaching(views, 0.99) == 2
    assert per_view_standard_error(views, 0.99) == pytest.approx(0.5 / np.sqrt(3))
    # one threshold (pooled precision) never reaches 99 % either
    assert global_threshold_recall(views, 0.99) == (0.0, None)
    # at 50 %: t = 0.9 (1/2) and t = 0.3 (2/4) qualify; 0.3 gives A 1/2, B 1, C 0
    recall, threshold = global_threshold_recall(views, 0.5)
    assert recall == pytest.approx(0.5) and threshold == 0.3
    # per-view AP: A 0.5 (1 label of 2 at precision 1), B 1, C 0
    assert per_view_average_precision(views) == pytest.approx(0.5)


def test_one_threshold_weights_views_not_labels() -> None:
    # every grasp lifts: A finds 1 of its 4 labels, B its only one
    views = [
        ViewPredictions.of([0.9], [True], [0.9, NO, NO, NO]),
        ViewPredictions.of([0.8], [True], [0.8]),
    ]
    assert pooled_recall(views, 0.99) == pytest.approx(2 / 5)
    recall, threshold = global_threshold_recall(views, 0.99)
    assert recall == pytest.approx((0.25 + 1.0) / 2) and threshold == 0.8


def test_the_per_view_reading_is_no_strict_bound_on_the_pooled_one() -> None:
    # B's 99 lifted grasps carry A's confident failure over 99 % pooled precision, while A on
    # its own never reaches it: pooled 1.0, per-view (0 + 1) / 2
    views = [
        ViewPredictions.of([0.9, 0.8], [False, True], [0.8]),
        ViewPredictions.of(np.full(99, 0.95), np.ones(99, bool), [0.95]),
    ]
    assert pooled_recall(views, 0.99) == 1.0
    assert per_view_recall(views, 0.99) == pytest.approx(0.5)


def test_views_without_labels_or_grasps() -> None:
    empty = ViewPredictions.of([], [], [NO, NO])  # labels, no grasps: counts 0
    unlabelled = ViewPredictions.of([0.5], [False], [])  # no labels: left out of the mean
    found = ViewPredictions.of([0.4], [True], [0.4])
    assert per_view_recall([empty, unlabelled, found], 0.99) == pytest.approx(0.5)
    # but its failure counts for the one pooled threshold
    assert global_threshold_recall([unlabelled, found], 0.99) == (0.0, None)
    assert np.isnan(per_view_recall([unlabelled], 0.99))
    assert np.isnan(per_view_standard_error([found], 0.99))
    m = view_metrics([empty, unlabelled, found], (0.99,))
    assert m["labelled_views"] == 2 and m["views_reaching_p99"] == 1
    with pytest.raises(EvaluationError, match="differ"):
        ViewPredictions.of([0.5, 0.4], [True], [])


def test_top_k_keeps_ties_and_the_labels_its_grasps_find() -> None:
    view = ViewPredictions.of([0.9, 0.8, 0.7], [True, False, True], [0.7, 0.9])
    one = view.top_k(1)
    np.testing.assert_array_equal(one.confidence, [0.9])
    np.testing.assert_array_equal(one.label_confidence, [NO, 0.9])
    assert view.top_k(5) is view
    tied = ViewPredictions.of([0.9, 0.9, 0.5], [True, False, True], [0.5]).top_k(1)
    assert len(tied.confidence) == 2 and np.all(tied.label_confidence == NO)
    with pytest.raises(EvaluationError, match="k must be"):
        view.top_k(0)
    # per view: top-1 finds 1 of 2 at 99 %; at 60 % all three grasps find both
    assert per_view_recall([one], 0.99) == 0.5
    assert per_view_recall([view.top_k(3)], 0.6) == 1.0
    curve = top_k_curve(_views(), [1, 2], 0.99)
    assert curve["k"] == [1, 2]
    assert curve["per_view"] == pytest.approx([0.5, 0.5])
    assert curve["pooled"] == [0.0, 0.0] and curve["mean"] == [0.0, 0.0]


def _study_views() -> list[dict]:
    """The views of :func:`_views` as agreement-study records of one planner, judged by the
    analytic check ("labels") and by execution ("sim", the same verdicts)."""
    views = []
    for i, v in enumerate(_views()):
        records = [
            {
                "planner": "p",
                "confidence": float(c),
                "check": {"labels": "positive" if ok else "collision"},
                "sim": {"success": bool(ok)},
            }
            for c, ok in zip(v.confidence, v.positive, strict=True)
        ]
        found = [None if not np.isfinite(c) else float(c) for c in v.label_confidence]
        views.append(
            {
                "scene_id": f"s{i}",
                "view_index": 0,
                "records": records,
                "num_labels": len(found),
                "label_confidence": {"p": {"labels": found, "sim": found}},
            }
        )
    return views


def test_the_agreement_study_reports_both_readings(tmp_path) -> None:
    curves = judge_curves(_study_views(), LEVELS)
    m = curves["p"]["sim"]
    assert m["recall_at_p99"] == 0.0
    assert m["view_recall_at_p99"] == pytest.approx(0.5)
    assert m["view_recall_at_p90"] == pytest.approx(0.5)
    assert m["views_reaching_p99"] == 2 and m["labelled_views"] == 3
    assert m["mean_recall_at_p99"] == 0.0 and m["mean_threshold_at_p99"] is None
    assert m["top_k"]["k"] == [1, 2] and m["top_k"]["per_view"] == pytest.approx([0.5, 0.5])
    study = tmp_path / "study"
    study.mkdir()
    lines = [json.dumps({"format": "x"})] + [json.dumps(v) for v in _study_views()]
    (study / "records.jsonl").write_text("\n".join(lines) + "\n")
    rows = rows_from_agreement([study])
    row = next(r for r in rows if r.judge == "sim")
    assert row.view_recall[0.99] == pytest.approx(0.5) and row.views_reaching[0.99] == 2
    assert row.recall[0.99] == 0.0 and row.labelled_views == 3
    table = levels_table(rows)
    assert "| p | sim | 0.0 % | 0.0 % | 0.0 % |" in table
    assert f"50.0 ± {100 * 0.5 / np.sqrt(3):.1f} %" in table and "| 2 / 3 |" in table
    assert plot_levels(rows, tmp_path / "fig6.png", LEVELS).is_file()


def _record(key: str, confidence, positive, labels) -> ViewRecord:
    return ViewRecord(
        scene_id=key,
        view_index=0,
        seconds=0.01,
        check_seconds=0.0,
        error=None,
        num_input_points=10,
        num_returned=len(confidence),
        confidence=np.asarray(confidence, float),
        outcome=np.where(positive, Outcome.POSITIVE, Outcome.COLLISION).astype(np.int8),
        label_confidence=np.asarray(labels, float),
        label_object=np.zeros(len(labels), np.int64),
        num_scene_labels=len(labels),
    )


def test_evaluate_reports_carry_the_view_average(tmp_path) -> None:
    records = [_record(f"s{i}", v.confidence, v.positive, v.label_confidence)
               for i, v in enumerate(_views())]  # fmt: skip
    result = RahpResult.from_records(records, RahpConfig(), "p")
    assert result.rahp == 0.0
    metrics = result.metrics()
    assert metrics["view_recall_at_p99"] == pytest.approx(0.5)
    assert metrics["views_reaching_p99"] == 2
    summary = result.to_json(views=False)
    assert summary["top_k"]["k"][:2] == [1, 2]
    assert summary["top_k"]["per_view"][0] == pytest.approx(0.5)
    # the comparison script reads them back from report.json
    path = tmp_path / "report.json"
    path.write_text(json.dumps({"planner": {"name": "p"}, "rahp": {"set": summary}}))
    (row,) = rows_from_reports([path])
    assert row.view_recall[0.99] == pytest.approx(0.5) and row.recall[0.99] == 0.0
    from graspnet2.pipelines.evaluate_report import markdown_report

    text = markdown_report("p", {"set": {"judge": "sim", **summary}}, None)
    assert "per-view RAHP (oracle t)" in text and "| 50.0 % | 0.0 % |" in text


def test_the_evaluation_report_shows_the_top5_precision() -> None:
    from graspnet2.pipelines.evaluate_report import markdown_report

    metrics = {"num_views": 3, "num_scenes": 1, "rahp": 0.0, "average_precision": 0.5}
    metrics |= {"seconds_per_view": 0.1, **view_metrics(_views())}
    rahp = {"all": {"metrics": metrics, "threshold": None, "target_precision": 0.99}}
    report = markdown_report("p", rahp, None)
    header, row = [line for line in report.splitlines() if line.startswith("| ")][:2]
    column = header.split(" | ").index("top-5 precision")
    assert row.split(" | ")[column] == "33.3 %"  # A 1/2, B 1/2, C 0
