"""Train from a resolved config file without Hydra (graspnet2.pipelines.plain, docs/training.md).

    python scripts/train_resolved.py conf/resolved/release_gpu.yaml \
        data.config.root=DIR data.config.extra_roots=[] data.config.num_workers=15 \
        run_dir=outputs/release_gpu/run1

In a checkout that is not installed, run it with ``PYTHONPATH=src``. Overrides are
``key.sub=value`` with YAML values; changing ``run_dir`` moves every path that was
resolved from it (checkpoints, logs). Needs torch, lightning, numpy, scipy and pyyaml only
(webdataset, fpsample and rerun-sdk are used when installed).
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from graspnet2.pipelines.plain import load_resolved, run_resolved


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawTextHelpFormatter
    )
    parser.add_argument("config", type=Path, help="a resolved training config (conf/resolved/)")
    parser.add_argument("overrides", nargs="*", help="key.sub=value")
    args = parser.parse_args()
    logging.basicConfig(level=logging.INFO, format="[%(asctime)s][%(name)s] %(message)s")
    metrics = run_resolved(load_resolved(args.config, args.overrides))
    print({k: round(v, 4) for k, v in metrics.items()})


if __name__ == "__main__":
    main()
