"""Evaluation entry point (Hydra app): ``python evaluate.py [+experiment=eval_NAME]``.

RAHP on labelled test scenes and simulated clutter removal for one planner; see
conf/evaluate.yaml and docs/evaluation.md. Running the same command again resumes.
"""

from __future__ import annotations

import sys

import hydra
from omegaconf import DictConfig

from graspnet2.pipelines import predictor_node  # noqa: F401 (the predictor config group)
from graspnet2.pipelines.paths import CONFIG_DIR


@hydra.main(version_base="1.3", config_path=str(CONFIG_DIR), config_name="evaluate")
def main(cfg: DictConfig) -> float:
    from graspnet2.pipelines.evaluate import run

    metrics = run(cfg)
    return float(metrics.get("rahp", metrics.get("clutter/known/success_rate", float("nan"))))


if __name__ == "__main__":
    # before Hydra composes: it would fail on a renamed group without naming the new one
    # (planner@grasp_planner.label_planner=paper -> labelling@grasp_planner.labelling=paper)
    from graspnet2.pipelines.config import ConfigError
    from graspnet2.pipelines.renamed_keys import check_renamed_overrides

    try:
        check_renamed_overrides(sys.argv[1:])
    except ConfigError as exc:
        raise SystemExit(f"evaluate.py: {exc}") from None
    main()
