"""Training entry point (Hydra app): ``python train.py +experiment=quickstart``.

See conf/train.yaml; sweeps: ``python train.py -m lit.optimizer.lr=1e-4,1e-3``.
"""

from __future__ import annotations

import hydra
from omegaconf import DictConfig

from graspnet2.pipelines.paths import CONFIG_DIR


@hydra.main(version_base="1.3", config_path=str(CONFIG_DIR), config_name="train")
def main(cfg: DictConfig) -> float | None:
    from graspnet2.pipelines.train import run

    metrics = run(cfg)
    return metrics.get(cfg.optimized_metric)


if __name__ == "__main__":
    main()
