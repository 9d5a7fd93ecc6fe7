"""The analytic check against simulated execution, grasp by grasp (docs/evaluation.md).

    python scripts/agreement_study.py --dataset outputs/urdf/dataset --out outputs/agreement \
        --planners network pointnetgpd gqcnn highest_point --top-k 10 --max-views 30

For each test view (spread evenly over the split), each planner (a conf/grasp_planner name,
built as evaluate.py builds it) plans on the observed cloud; its first ``--top-k``
grasps are checked analytically (RAHP's check and the variants of
``graspnet2.eval.agreement.CHECK_VARIANTS``) and executed in the clutter simulator from the
same settled scene (``graspnet2.sim.trial``). One JSON line per view goes to
``OUT/records.jsonl`` as it finishes, so running the command again resumes; ``OUT/summary.json``
holds the confusion matrices and per-planner precisions. ``--planner-override NAME.KEY=VALUE``
changes a planner's config (e.g. ``pointnetgpd.num_samples=200``). ``--label-sources P C``
adds, per view, P of its label grasps and C of label generation's unchecked candidates
(``graspnet2.eval.label_candidates``).
"""

from __future__ import annotations

import argparse
import json
import logging
import time
import zlib
from pathlib import Path

import numpy as np

from graspnet2.atomic import atomic_write_json
from graspnet2.data.manifest import load_manifest
from graspnet2.data.shards import iter_shard
from graspnet2.eval.agreement import CHECK_VARIANTS, recheck, study_view
from graspnet2.eval.agreement_summary import agreement_figure, summarise, summary_markdown
from graspnet2.eval.judges.scenes import labelling_from_dataset
from graspnet2.eval.label_candidates import LabelCandidateConfig, label_sources
from graspnet2.pipelines.grasp_planners import build_planner, composed_planner_node
from graspnet2.sim.trial import SceneTrials, TrialConfig

log = logging.getLogger("agreement_study")
FORMAT = "graspnet2.agreement_records"


def build_planners(names: list[str], overrides: list[str], output_dir: str) -> dict:
    planners = {}
    for name in names:
        extra = [
            f"grasp_planner.{o.split('.', 1)[1]}" for o in overrides if o.startswith(name + ".")
        ]
        node = composed_planner_node(name, [f"paths.output_dir={output_dir}", *extra])
        planners[name] = build_planner(node)
    return planners


def spread_views(root: Path, split: str, limit: int | None, part: tuple[int, int] = (0, 1)):
    """At most ``limit`` views of ``split``, spread evenly; of those, every ``part[1]``-th
    from ``part[0]`` (parallel processes each take one part)."""
    manifest = load_manifest(root)
    total = manifest.num_samples(split)
    stride = 1 if limit is None else max(1, total // max(1, limit))
    i = taken = 0
    for shard in manifest.shards.get(split, ()):
        for sample in iter_shard(shard.path):
            if i % stride == 0 and (limit is None or taken < limit):
                if taken % part[1] == part[0]:
                    yield sample
                taken += 1
            i += 1


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawTextHelpFormatter
    )
    parser.add_argument("--dataset", type=Path)
    parser.add_argument("--out", type=Path, default=Path("outputs/agreement"))
    parser.add_argument(
        "--planners", nargs="*", default=["network", "pointnetgpd", "gqcnn", "highest_point"]
    )
    parser.add_argument("--planner-override", nargs="*", default=[])
    parser.add_argument("--split", default="test")
    parser.add_argument("--top-k", type=int, default=10)
    parser.add_argument("--max-views", type=int, default=None)
    parser.add_argument(
        "--shard",
        nargs=2,
        type=int,
        default=[0, 1],
        metavar=("INDEX", "COUNT"),
        help="this process takes every COUNT-th of the chosen views from INDEX",
    )
    parser.add_argument("--max-grasps", type=int, default=None, help="stop after this many grasps")
    parser.add_argument("--output-dir", default="outputs", help="paths.output_dir of the planners")
    parser.add_argument(
        "--label-sources",
        nargs=2,
        type=int,
        default=[0, 0],
        metavar=("POSITIVES", "CANDIDATES"),
        help="per view, also study this many of its label grasps and of label generation's "
        "unchecked candidates (graspnet2.eval.label_candidates)",
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of the label sources' draws")
    parser.add_argument(
        "--recheck",
        action="store_true",
        help="recompute every check variant of the stored records (no planning, no simulation)",
    )
    parser.add_argument(
        "--pool",
        nargs="*",
        type=Path,
        help="only summarise: pool the records.jsonl of these study directories into OUT",
    )
    parser.add_argument(
        "--figure",
        nargs=2,
        metavar=("VARIANT", "PATH"),
        help="with --pool: write VARIANT's pooled agreement (kappa, precision, recall, grasps; "
        "per study and per source) to PATH, e.g. docs/figures/agreement_summary.json",
    )
    args = parser.parse_args()
    if args.pool:
        studies: dict[str, list] = {}
        for d in args.pool:
            studies[d.name] = []
            for line in (d / "records.jsonl").read_text().splitlines()[1:]:
                studies[d.name] += json.loads(line)["records"]
        pooled = [r for rs in studies.values() for r in rs]
        args.out.mkdir(parents=True, exist_ok=True)
        summary = {"settings": {"pooled": [str(d) for d in args.pool]}, **summarise(pooled)}
        atomic_write_json(args.out / "summary.json", summary, indent=1)
        (args.out / "summary.md").write_text(summary_markdown(summary) + "\n")
        if args.figure:
            variant, figure = args.figure
            atomic_write_json(Path(figure), agreement_figure(variant, studies), indent=1)
        print(json.dumps({k: summary[k] for k in ("num_grasps", "variants", "planners")}, indent=1))
        return
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    import torch

    torch.set_num_threads(1)
    if args.dataset is None:
        raise SystemExit("--dataset is required (unless --pool)")
    setup = labelling_from_dataset(args.dataset)
    builder = setup.builder()
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    path = out / "records.jsonl"
    header = {
        "format": FORMAT,
        "dataset": str(args.dataset.resolve()),
        "split": args.split,
        "planners": args.planners,
        "planner_overrides": args.planner_override,
        "top_k": args.top_k,
        # which grasps are studied: the planner's first top_k (studies made before 2026-12-25
        # took the top_k of highest category_prob and lack this key, so they do not resume)
        "order": "planner",
        "variants": list(CHECK_VARIANTS),
    }
    if any(args.label_sources):  # absent otherwise: studies made before it still resume
        header["label_sources"] = [*args.label_sources, args.seed]
    done: dict[tuple[str, int], list] = {}
    if path.is_file() and path.stat().st_size:
        data = path.read_bytes()
        if not data.endswith(b"\n"):  # a line cut off by a killed run
            path.write_bytes(data[: data.rfind(b"\n") + 1])
        lines = path.read_text().splitlines()
        stored = json.loads(lines[0])
        # a recheck recomputes every variant: records of another variant list (or of the
        # earlier grasp order) are its input
        same = (
            {k: v for k, v in stored.items() if k not in ("variants", "order")}
            == {k: v for k, v in header.items() if k not in ("variants", "order")}
            if args.recheck
            else stored == header
        )
        if not same:
            raise SystemExit(f"{path} holds records of other settings; use another --out")
        for line in lines[1:]:
            view = json.loads(line)
            done[(view["scene_id"], view["view_index"])] = view["records"]
        log.info("resuming: %d views, %d grasps", len(done), sum(map(len, done.values())))
    else:
        path.write_text(json.dumps(header) + "\n")
    if args.recheck:
        rechecked = []
        for line in path.read_text().splitlines()[1:]:
            view = json.loads(line)
            if not view["records"] or not view.get("object_names"):
                rechecked.append(view)
                continue
            objects = [builder.load(n) for n in view["object_names"]]
            rechecked.append(recheck(view, objects, setup.gripper, setup.config))
        header["variants"] = list(CHECK_VARIANTS)
        text = "".join(json.dumps(v) + "\n" for v in [header, *rechecked])
        tmp = path.with_suffix(".tmp")
        tmp.write_text(text)
        tmp.replace(path)
        records = [r for v in rechecked for r in v["records"]]
        summary = {"settings": header, **summarise(records)}
        atomic_write_json(out / "summary.json", summary, indent=1)
        print(json.dumps({k: summary[k] for k in ("num_grasps", "variants", "planners")}, indent=1))
        return
    planners = build_planners(args.planners, args.planner_override, args.output_dir)
    records = [r for rs in done.values() for r in rs]
    t0 = time.perf_counter()

    def trials(objects, T):
        return SceneTrials(objects, T, setup.gripper, TrialConfig())

    draw_config = LabelCandidateConfig.from_labelling(
        setup.labelling,
        positives_per_view=args.label_sources[0],
        candidates_per_view=args.label_sources[1],
    )

    def label_draws(sample, objects):
        # one generator per view: a resumed study draws what the first run would have
        rng = np.random.default_rng([args.seed, zlib.crc32(sample.key.encode())])
        return lambda T: label_sources(sample, objects, T, setup.gripper, draw_config, rng)

    with path.open("a") as handle:
        for sample in spread_views(args.dataset, args.split, args.max_views, tuple(args.shard)):
            if args.max_grasps is not None and len(records) >= args.max_grasps:
                break
            key = (sample.scene_id, int(sample.view_index))
            if key in done:
                continue
            objects = [builder.load(n) for n in sample.object_names]
            view = study_view(
                sample,
                planners,
                objects,
                setup.gripper,
                setup.config,
                trials,
                args.top_k,
                sources=label_draws(sample, objects) if any(args.label_sources) else None,
            )
            line = {
                "scene_id": key[0],
                "view_index": key[1],
                "object_names": list(sample.object_names),
                **view,
            }
            handle.write(json.dumps(line) + "\n")
            handle.flush()
            records += view["records"]
            log.info(
                "%s view %d: %d grasps (%d total, %.0f s)",
                *key,
                len(view["records"]),
                len(records),
                time.perf_counter() - t0,
            )
    summary = {"settings": header, **summarise(records)}
    atomic_write_json(out / "summary.json", summary, indent=1)
    print(json.dumps({k: summary[k] for k in ("num_grasps", "variants", "planners")}, indent=1))


if __name__ == "__main__":
    main()
