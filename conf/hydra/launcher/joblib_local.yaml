# @package hydra.launcher
# Local parallel multirun: one process per job, e.g.
#   python datagen/generate.py -m hydra/launcher=joblib_local shard.count=2 shard.index=0,1 num_workers=1
defaults:
  - joblib
n_jobs: -1
