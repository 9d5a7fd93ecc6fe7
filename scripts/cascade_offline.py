"""How far re-ranking the network's first grasps can take its first-5 precision, read from a
cached candidate split of ``+experiment=cascade_classifier`` (the network's first 32 grasps per
view, each with the analytic check's verdict, its closing-region points and the network's key):

    python scripts/cascade_offline.py outputs/baselines/cache/pointnetgpd-test-<key>.npz \
        --classifier proposals=models/baselines/cascade_classifier.ckpt \
        --out docs/figures/cascade_offline_test.json

Per view, the first 5 in each order pass the check (the precision a robot would meet): the
network's own order, ``P_classifier ** w x key`` for each classifier and weight (the cascade,
``grasp_planner=cascade``), and the oracle order (the check's positives first: the ceiling of
any re-ranking of these 32). A classifier must have been trained on the cache's features (its
box, ``context_m``): one that was not is refused. The classifier reads the cached points
(float16, drawn with the build's generator), so its figures approximate the cascade planner's;
RAHP on the same split (``evaluate.py tasks=[rahp] grasp_planner=cascade``) gives the planner's own.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from graspnet2.baselines.planners import classifier_probabilities, load_baseline

WEIGHTS = (0.0, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0)


def first_k(view: np.ndarray, key: np.ndarray, positive: np.ndarray, k: int) -> float:
    """Mean over views of the share of each view's ``k`` highest-key grasps that are positive."""
    shares = []
    for v in np.unique(view):
        idx = np.flatnonzero(view == v)
        top = idx[np.argsort(-key[idx], kind="stable")[:k]]
        shares.append(float(positive[top].mean()))
    return float(np.mean(shares))


def _check_features(cached: dict | None, trained: dict, path: str) -> None:
    """Refuse a classifier trained on other features than the cache holds (unset fields are
    their defaults: a checkpoint from before ``context_m`` read the closing region alone).
    """
    if cached is None:
        print(f"warning: the cache does not record its features; {path} is not checked")
        return
    keys = set(cached) | set(trained)
    default = {"context_m": 0.0}
    differ = {k for k in keys if cached.get(k, default.get(k)) != trained.get(k, default.get(k))}
    if differ:
        raise SystemExit(
            f"{path} was trained on other features than the cache's: "
            + ", ".join(f"{k} {trained.get(k)} (cache {cached.get(k)})" for k in sorted(differ))
        )


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawTextHelpFormatter
    )
    parser.add_argument("cache", type=Path, help="a proposals candidate cache (.npz)")
    parser.add_argument("--classifier", nargs="*", default=[], help="NAME=CHECKPOINT")
    parser.add_argument("--k", type=int, default=5)
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    with np.load(args.cache) as data:
        arrays = {k: data[k] for k in data.files}
    if "rank_key" not in arrays:
        raise SystemExit(f"{args.cache} holds no rank_key: not a proposals cache")
    keep = arrays["source"] == 0  # the network's proposals (label grasps carry key -1)
    view, key = arrays["view"][keep], arrays["rank_key"][keep].astype(np.float64)
    positive = arrays["label"][keep] > 0.5
    # the network's own order is the cached one (its key, but grasps demoted for an unseen
    # fingertip come last whatever their key)
    order = -np.arange(len(view), dtype=np.float64)
    result = {
        "cache": str(args.cache),
        "views": int(len(np.unique(view))),
        "grasps": int(len(view)),
        "positive_share": float(positive.mean()),
        "k": args.k,
        "network": first_k(view, order, positive, args.k),
        "oracle": first_k(view, positive * 1e9 + order, positive, args.k),
        "cascade": {},
    }
    points = arrays["points"][keep].astype(np.float32)
    cached = json.loads(str(arrays["features"])) if "features" in arrays else None
    for item in args.classifier:
        name, _, path = item.partition("=")
        net, spec = load_baseline(path, "pointnetgpd")
        _check_features(cached, dict(spec.get("features") or {}), path)
        prob = classifier_probabilities(net, [points], 512)
        result["cascade"][name] = {
            "checkpoint": path,
            **{
                f"w{w:g}": first_k(view, prob**w * np.maximum(key, 0), positive, args.k)
                for w in WEIGHTS
            },
            "classifier_only": first_k(view, prob, positive, args.k),
        }
    text = json.dumps(result, indent=1)
    print(text)
    if args.out:
        args.out.write_text(text + "\n")


if __name__ == "__main__":
    main()
