"""Grasp prediction entry point (Hydra app): ``python predict.py checkpoint=PATH input=FILE``.

See conf/predict.yaml and docs/inference.md.
"""

from __future__ import annotations

import hydra
from omegaconf import DictConfig

from graspnet2.pipelines import predictor_node  # noqa: F401 (the predictor config group)
from graspnet2.pipelines.paths import CONFIG_DIR


@hydra.main(version_base="1.3", config_path=str(CONFIG_DIR), config_name="predict")
def main(cfg: DictConfig) -> float:
    from graspnet2.pipelines.predict import run

    metrics = run(cfg)
    return metrics["num_grasps"]


if __name__ == "__main__":
    main()
