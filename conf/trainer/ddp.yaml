# Data-parallel training: `trainer=ddp trainer.devices=N` (CPU processes communicate over gloo;
# on GPUs use trainer.accelerator=gpu). Each rank streams its own share of the shards.
defaults:
  - cpu
strategy: ddp
devices: 2
num_nodes: 1
sync_batchnorm: false
