"""Do the release planner's colliding grasps reach into space the camera did not see?

    python scripts/occlusion_study.py --dataset outputs/ycb/dataset --split val \
        --max-views 100 --out outputs/occlusion/ycb_val.npz

Per view (spread evenly over the split), the planner (a conf/grasp_planner name, built as
evaluate.py builds it) plans on the observed cloud; each of its grasps is checked by RAHP's
analytic check and, beside it, the open gripper's boxes are sampled on a grid and each sample
is projected into the view's camera: a sample farther from the camera than the observed
surface at its pixel lies in space the camera did not see (the unseen rest of an object, or
free space in its shadow). The per-grasp verdicts, keys and occlusion depths go to ``--out``
(.npz), which ``--report`` reads back to print first-5 precision with the occluded grasps
moved last at several depths.
"""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path

import numpy as np
from tqdm import tqdm

from graspnet2.atomic import atomic_write_json
from graspnet2.eval.grasp_planner import call_planner
from graspnet2.eval.judges.scenes import labelling_from_dataset
from graspnet2.eval.rahp.loop import planner_input
from graspnet2.eval.rahp.matching import RahpConfig
from graspnet2.geometry.occlusion import behind_surface_m, observed_depth_image
from graspnet2.siblings import load_sibling

log = logging.getLogger("occlusion_study")
_agreement = load_sibling(__file__, "agreement_study")

#: depths (metres behind the observed surface) at which a box sample counts as unseen
DEPTHS_M = (0.0, 0.005, 0.01, 0.02, 0.03, 0.05)


def study(args: argparse.Namespace) -> dict[str, np.ndarray]:
    planner = _agreement.build_planners([args.planner], args.override, args.output_dir)[
        args.planner
    ]
    builder = labelling_from_dataset(args.dataset).builder()
    rows: dict[str, list] = {k: [] for k in ("view", "rank", "outcome", "behind", "box")}
    config = RahpConfig()
    views = _agreement.spread_views(args.dataset, args.split, args.max_views)
    for v, sample in enumerate(tqdm(views, total=args.max_views, desc="views", unit="view")):
        observation = planner_input(sample, config)
        grasps = call_planner(planner, observation).grasps
        if not len(grasps):
            continue
        check = builder.checker(sample).check(grasps)
        depth = observed_depth_image(
            observation.points_scene, observation.T_scene_cam, observation.intrinsics
        )
        behind = behind_surface_m(
            depth, observation.T_scene_cam, observation.intrinsics, grasps.poses, builder.gripper
        )
        K = len(grasps)
        rows["view"].append(np.full(K, v))
        rows["rank"].append(np.arange(K))
        rows["outcome"].append(check.outcome)
        rows["behind"].append(behind.max(axis=1))
        rows["box"].append(behind)
        log.debug("view %d: %d grasps, %d positive", v, K, int(check.positive.sum()))
    return {k: np.concatenate(v) for k, v in rows.items()}


def first_k(view: np.ndarray, order_key: np.ndarray, positive: np.ndarray, k: int) -> float:
    """Mean over views of the share of each view's ``k`` lowest-key grasps that are positive."""
    shares = []
    for v in np.unique(view):
        idx = np.flatnonzero(view == v)
        top = idx[np.argsort(order_key[idx], kind="stable")[:k]]
        shares.append(float(positive[top].mean()))
    return float(np.mean(shares))


def report(data: dict[str, np.ndarray], k: int = 5) -> dict:
    view, rank, outcome = data["view"], data["rank"], data["outcome"]
    positive = outcome == 0
    out = {"views": int(len(np.unique(view))), "grasps": int(len(view))}
    out["planner_order"] = first_k(view, rank.astype(float), positive, k)
    for part, behind in (("any_box", data["behind"]), ("fingers", data["box"][:, :2].max(1))):
        for d in DEPTHS_M:
            unseen = behind > d
            key = rank + 1000.0 * unseen  # a stable partition: the unseen ones last
            out[f"{part}_demoted_{d}"] = first_k(view, key, positive, k)
            # what a filter would remove: as often positive as what it keeps?
            out[f"{part}_positive_rate_unseen_seen_{d}"] = [
                float(positive[unseen].mean()) if unseen.any() else None,
                float(positive[~unseen].mean()) if (~unseen).any() else None,
            ]
            out[f"{part}_collision_rate_unseen_seen_{d}"] = [
                float((outcome[unseen] == 1).mean()) if unseen.any() else None,
                float((outcome[~unseen] == 1).mean()) if (~unseen).any() else None,
            ]
            out[f"{part}_share_unseen_{d}"] = {
                name: float(unseen[outcome == code].mean()) if (outcome == code).any() else None
                for name, code in (("positive", 0), ("collision", 1), ("no_fc", 4))
            }
    return out


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawTextHelpFormatter
    )
    parser.add_argument("--dataset", type=Path)
    parser.add_argument("--split", default="val")
    parser.add_argument("--max-views", type=int, default=100)
    parser.add_argument("--planner", default="cascade")
    parser.add_argument("--override", nargs="*", default=[])
    parser.add_argument("--output-dir", default="outputs")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--report", action="store_true", help="read --out and print")
    parser.add_argument("--json", type=Path, help="also write the report here")
    args = parser.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    if not args.report:
        data = study(args)
        args.out.parent.mkdir(parents=True, exist_ok=True)
        np.savez(args.out, **data)
    with np.load(args.out) as f:
        data = {k: f[k] for k in f.files}
    result = {"dataset": str(args.dataset), "split": args.split, **report(data)}
    print(json.dumps(result, indent=1))
    if args.json:
        atomic_write_json(args.json, result)


if __name__ == "__main__":
    main()
