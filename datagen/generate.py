"""Data generation entry point (Hydra app). See datagen/README.md for large runs.

python datagen/generate.py stage=objects objects=random_urdfs objects.limit=20
"""

from __future__ import annotations

import sys

import hydra
from omegaconf import DictConfig

from graspnet2.pipelines.paths import CONFIG_DIR


@hydra.main(version_base="1.3", config_path=str(CONFIG_DIR), config_name="datagen")
def main(cfg: DictConfig) -> float:
    from graspnet2.pipelines.datagen import run

    metrics = run(cfg)
    return metrics.get("planned", 0.0)


if __name__ == "__main__":
    # before Hydra composes: it would fail on a renamed group without naming the new one
    from graspnet2.pipelines.config import ConfigError
    from graspnet2.pipelines.renamed_keys import check_renamed_overrides

    try:
        check_renamed_overrides(sys.argv[1:])
    except ConfigError as exc:
        raise SystemExit(f"datagen/generate.py: {exc}") from None
    main()
