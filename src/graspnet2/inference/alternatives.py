"""The next most probable rotation bins of each point, as alternative opening vectors.

The rotation head classifies the opening vector's angle about n into K bins and inference
takes the most probable one. Its misses are mostly one bin off, at points with a single valid
bin (docs/model_card.md, "Rotation validity"), and a grasp whose fingers land on the object or
its neighbour is then dropped by the collision filter, so the point gives no grasp at all. With
``PredictorConfig.rotation_alternatives = A``, each point's A most probable bins are built into
grasps, most probable first, and the point keeps the first that passes the depth, collision
and ground filters (``postprocess._staged_geometry``, ``first_per_point``): the observed cloud
chooses among the bins the head finds likely. A = 1 is the head's bin alone.
"""

from __future__ import annotations

import numpy as np
import torch

from graspnet2.inference.postprocess import PointPredictions
from graspnet2.nn.heads import bin_centre_openings


def bin_alternatives(output: object, count: int) -> tuple[torch.Tensor, torch.Tensor] | None:
    """The ``count`` most probable bins' opening vectors and probabilities, best first.

    Args:
        output: a network output with ``normal`` (B, N, 3) and ``rotation_bin_logits``
            (B, N, K), or None there (a regressed r has no alternatives).
        count: A, at most K (fewer are returned when K is smaller).

    Returns:
        (B, N, A, 3) unit opening vectors at the bin centres about the predicted normal, and
        (B, N, A) their sigmoid probabilities (as ``nn.heads.rotation_confidence`` reads the
        first); None for a regressed r.
    """
    logits = getattr(output, "rotation_bin_logits", None)
    if logits is None:
        return None
    k = min(int(count), logits.shape[-1])
    top, bins = logits.float().topk(k, dim=-1)  # sorted: the head's own bin first
    normal = output.normal.float()[..., None, :].expand(*bins.shape, 3)  # type: ignore[attr-defined]
    return bin_centre_openings(normal, bins, logits.shape[-1]), torch.sigmoid(top)


def with_alternatives(
    predictions: PointPredictions, rotation: np.ndarray, confidence: np.ndarray
) -> PointPredictions:
    """``predictions`` followed by rows for each point's alternative bins.

    Args:
        predictions: one row per point, the head's bin (``alternative`` 0).
        rotation: (K, A, 3) the points' A most probable bins' opening vectors, the head's first.
        confidence: (K, A) their probabilities.

    Returns:
        K x A rows: the given K, then for j = 1..A-1 the K rows of bin j (``alternative`` j),
        the same point, score, category and normal.
    """
    count = rotation.shape[1]
    if count <= 1 or not len(predictions):
        return predictions
    repeat = np.tile(np.arange(len(predictions)), count - 1)
    extra = predictions.rows(repeat)
    return PointPredictions.concatenate(
        [
            predictions,
            PointPredictions(
                extra.index,
                extra.score,
                extra.category_prob,
                extra.normal,
                rotation[:, 1:].transpose(1, 0, 2).reshape(-1, 3),
                confidence[:, 1:].T.reshape(-1),
                np.repeat(np.arange(1, count), len(predictions)),
            ),
        ]
    )
