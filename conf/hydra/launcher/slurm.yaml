# @package hydra.launcher
# SLURM through submitit: one array task per multirun job, e.g.
#   python datagen/generate.py -m hydra/launcher=slurm shard.count=64 'shard.index=range(64)'
defaults:
  - submitit_slurm
timeout_min: 240
cpus_per_task: 8
mem_gb: 16
nodes: 1
tasks_per_node: 1
partition: null
array_parallelism: 64
