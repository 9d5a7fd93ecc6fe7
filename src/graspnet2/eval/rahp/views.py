"""Recall at high precision averaged over views, next to the pooled sweep of :mod:`.pr_curve`.

The pooled RAHP (:class:`graspnet2.eval.rahp.records.RahpResult`) sweeps one confidence
threshold over the predictions of all views: one failure among the most confident grasps of
any view keeps the pooled precision below 99 % at every threshold that finds a label. The
paper's Fig. 6 (a) plots the *average* RAHP; these readings average over views instead:

* **per-view threshold** (:func:`per_view_recall`): each view gets its own threshold, the one
  with the largest recall of that view's labels at which that view's precision reaches the
  target; the recalls are averaged over the views with labels. Choosing the threshold per view
  needs the view's verdicts, which a deployed robot does not have: an oracle choice, an
  optimistic reading. It is usually above the pooled number but not a bound in the strict
  sense: a view whose most confident grasp fails gets 0 under its own threshold even where
  the other views lift the pooled precision over the target.
* **one threshold, recall averaged** (:func:`global_threshold_recall`): the pooled sweep's
  thresholds (pooled precision >= target, as a robot calibrates once), the recall of each view
  at that threshold averaged over views: the pooled recall weighted per view instead of per
  label. It is 0 wherever the pooled RAHP is 0.
* **against grasps kept per view** (:func:`top_k_curve`): both readings with only each view's
  k most confident grasps, the analogue of Fig. 6's x-axis (the paper's sampled points).

Views without labels have no recall and are left out of every average; a view with labels but
no grasps counts 0.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from graspnet2.eval.errors import EvaluationError
from graspnet2.eval.rahp.pr_curve import pr_curve


@dataclass(frozen=True, eq=False)
class ViewPredictions:
    """One view's judged predictions and its labels.

    Attributes:
        confidence: (P,) confidences of the judged predictions, in the order the planner
            returned them (its ranking, best first; :meth:`top_k` reorders by confidence).
        positive: (P,) the judge's verdicts.
        label_confidence: (L,) per visible label, the best confidence of a positive prediction
            that finds it (-inf: never found).
    """

    confidence: np.ndarray
    positive: np.ndarray
    label_confidence: np.ndarray

    @classmethod
    def of(cls, confidence: Any, positive: Any, label_confidence: Any) -> ViewPredictions:
        """The predictions of one view from array-likes (None label confidences become -inf)."""
        conf = np.asarray(confidence, dtype=np.float64).reshape(-1)
        pos = np.asarray(positive, dtype=bool).reshape(-1)
        lab = np.asarray(
            [-np.inf if c is None else float(c) for c in np.asarray(label_confidence).reshape(-1)],
            dtype=np.float64,
        )
        if conf.shape != pos.shape:
            raise EvaluationError(f"confidence {conf.shape} and positive {pos.shape} differ")
        return cls(conf, pos, lab)

    def top_k(self, k: int) -> ViewPredictions:
        """Only the ``k`` most confident predictions (ties with the k-th are kept too, as a
        threshold at its confidence keeps them); a label stays found when its best positive
        match is among them (every other match of it is less confident).
        """
        if k < 1:
            raise EvaluationError(f"k must be >= 1, got {k}")
        if len(self.confidence) <= k:
            return self
        cut = np.sort(self.confidence)[::-1][k - 1]
        keep = self.confidence >= cut
        lab = np.where(self.label_confidence >= cut, self.label_confidence, -np.inf)
        return ViewPredictions(self.confidence[keep], self.positive[keep], lab)


def _labelled(views: Iterable[ViewPredictions]) -> list[ViewPredictions]:
    return [v for v in views if len(v.label_confidence)]


def view_recalls(views: Sequence[ViewPredictions], target: float) -> np.ndarray:
    """(V,) each view's recall at ``target`` precision under its own threshold (0 where it
    never reaches it), for the V views with labels.
    """
    return np.array(
        [
            pr_curve(v.confidence, v.positive, v.label_confidence).recall_at_precision(target)[0]
            for v in _labelled(views)
        ],
        dtype=np.float64,
    )


def per_view_recall(views: Sequence[ViewPredictions], target: float) -> float:
    """Mean over the views with labels of each view's recall at ``target`` precision under its
    own threshold (0 for a view that never reaches it); NaN without such views.
    """
    recalls = view_recalls(views, target)
    return float(np.mean(recalls)) if len(recalls) else float("nan")


def per_view_standard_error(views: Sequence[ViewPredictions], target: float) -> float:
    """The standard error of :func:`per_view_recall` over the views (sample std / sqrt(V));
    NaN with fewer than two views with labels.
    """
    recalls = view_recalls(views, target)
    if len(recalls) < 2:
        return float("nan")
    return float(np.std(recalls, ddof=1) / np.sqrt(len(recalls)))


def per_view_average_precision(views: Sequence[ViewPredictions]) -> float:
    """Mean over the views with labels of each view's own AP (0 without predictions)."""
    labelled = _labelled(views)
    if not labelled:
        return float("nan")
    return float(
        np.mean(
            [
                pr_curve(v.confidence, v.positive, v.label_confidence).average_precision()
                for v in labelled
            ]
        )
    )


def per_view_reaching(views: Sequence[ViewPredictions], target: float) -> int:
    """How many views with labels find a label at ``target`` precision under their own
    threshold.
    """
    return int(np.sum(view_recalls(views, target) > 0))


def global_threshold_recall(
    views: Sequence[ViewPredictions], target: float
) -> tuple[float, float | None]:
    """(mean view recall, threshold): the largest recall averaged over the views with labels
    at one threshold whose pooled precision reaches ``target`` (the lowest such threshold on
    ties); (0, None) when none does, NaN without labelled views.
    """
    labelled = _labelled(views)
    if not labelled:
        return float("nan"), None
    conf = np.concatenate([v.confidence for v in views]) if views else np.zeros(0)
    pos = np.concatenate([v.positive for v in views]) if views else np.zeros(0, bool)
    pooled = pr_curve(conf, pos, np.zeros(0))  # thresholds and pooled precision only
    feasible = np.flatnonzero(pooled.precision >= target - 1e-12)
    if not len(feasible):
        return 0.0, None
    t = pooled.thresholds[feasible]
    mean = np.mean(
        [
            (len(v.label_confidence) - np.searchsorted(np.sort(v.label_confidence), t, "left"))
            / len(v.label_confidence)
            for v in labelled
        ],
        axis=0,
    )
    k = int(np.argmax(mean + 1e-12 * np.arange(len(t))))  # ties: the lowest threshold
    return float(mean[k]), float(t[k])


def first_k_precision(views: Sequence[ViewPredictions], k: int = 5) -> float | None:
    """The share of each view's first ``k`` grasps, in the planner's own order, that the judge
    passes, averaged over the views with a grasp: the precision of the grasps a robot would
    execute, however the planner ranks them (not by confidence). None: no view has a grasp.
    """
    if k < 1:
        raise EvaluationError(f"k must be >= 1, got {k}")
    shares = [float(np.mean(v.positive[:k])) for v in views if len(v.positive)]
    return float(np.mean(shares)) if shares else None


def view_metrics(
    views: Sequence[ViewPredictions], targets: Iterable[float] = (0.99, 0.95, 0.9)
) -> dict[str, float | int | None]:
    """The view-averaged numbers at each target, keyed for reports: ``view_recall_at_pNN``
    (per-view threshold), ``view_recall_se_at_pNN`` (its standard error over views),
    ``views_reaching_pNN`` (views with a label found under it),
    ``mean_recall_at_pNN`` and ``mean_threshold_at_pNN`` (one threshold),
    ``view_average_precision``, ``labelled_views`` and ``top5_precision``
    (:func:`first_k_precision`). NaN is None.
    """
    out: dict[str, float | int | None] = {
        "labelled_views": len(_labelled(views)),
        "view_average_precision": _none_if_nan(per_view_average_precision(views)),
        "top5_precision": first_k_precision(views, 5),
    }
    for target in targets:
        key = round(100 * target)
        recalls = view_recalls(views, target)
        out[f"view_recall_at_p{key}"] = _none_if_nan(
            float(np.mean(recalls)) if len(recalls) else float("nan")
        )
        out[f"view_recall_se_at_p{key}"] = _none_if_nan(per_view_standard_error(views, target))
        out[f"views_reaching_p{key}"] = int(np.sum(recalls > 0))
        recall, threshold = global_threshold_recall(views, target)
        out[f"mean_recall_at_p{key}"] = _none_if_nan(recall)
        out[f"mean_threshold_at_p{key}"] = threshold
    return out


def top_k_curve(
    views: Sequence[ViewPredictions], ks: Iterable[int], target: float = 0.99
) -> dict[str, list]:
    """Recall at ``target`` precision with each view's ``k`` most confident predictions, for
    each k: ``per_view`` (per-view threshold, averaged), ``mean`` (one threshold, averaged)
    and ``pooled`` (the pooled RAHP of those predictions). NaN is None.
    """
    out: dict[str, list] = {"k": [], "per_view": [], "mean": [], "pooled": []}
    for k in ks:
        kept = [v.top_k(int(k)) for v in views]
        out["k"].append(int(k))
        out["per_view"].append(_none_if_nan(per_view_recall(kept, target)))
        out["mean"].append(_none_if_nan(global_threshold_recall(kept, target)[0]))
        out["pooled"].append(_none_if_nan(pooled_recall(kept, target)))
    return out


def pooled_recall(views: Sequence[ViewPredictions], target: float) -> float:
    """The pooled RAHP of the views (one threshold, recall over all their labels)."""
    if not views:
        return float("nan")
    curve = pr_curve(
        np.concatenate([v.confidence for v in views]),
        np.concatenate([v.positive for v in views]),
        np.concatenate([v.label_confidence for v in views]),
    )
    return curve.recall_at_precision(target)[0]


def _none_if_nan(value: float | None) -> float | None:
    return None if value is None or not np.isfinite(value) else float(value)
