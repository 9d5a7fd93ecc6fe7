"""Build and cache one split's candidates of a baseline experiment, so that the splits of a
long labelling (``+experiment=cascade_classifier``: the network's proposals on 2,600 views)
can run in parallel processes before ``train.py`` reads the caches:

    python scripts/build_candidates.py +experiment=cascade_classifier +build_split=train &
    python scripts/build_candidates.py +experiment=cascade_classifier +build_split=val

The config is train.py's (the same overrides give the same cache file); a split whose cache
exists is not rebuilt.
"""

from __future__ import annotations

import logging

import hydra
from hydra.utils import instantiate
from omegaconf import DictConfig

from graspnet2.pipelines.paths import CONFIG_DIR

log = logging.getLogger(__name__)


@hydra.main(version_base="1.3", config_path=str(CONFIG_DIR), config_name="train")
def main(cfg: DictConfig) -> None:
    from graspnet2.baselines.candidate_data import CandidateDataModule
    from graspnet2.baselines.candidates import load_candidates
    from graspnet2.pipelines.train import apply_runtime_config

    split = cfg.get("build_split")
    if split not in ("train", "val", "test"):
        raise SystemExit(f"+build_split=train|val|test is required, got {split!r}")
    datamodule = instantiate(cfg.data)
    if not isinstance(datamodule, CandidateDataModule):
        raise SystemExit(f"data is a {type(datamodule).__name__}, not a baseline's candidates")
    apply_runtime_config(cfg)
    arrays = load_candidates(datamodule.config, split)
    paths = [str(p) for p in datamodule.config.cache_paths(split)]
    log.info("%s: %d candidates in %s", split, len(arrays["label"]), paths)


if __name__ == "__main__":
    main()
