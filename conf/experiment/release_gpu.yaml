# @package _global_
# The release pipeline's training on one CUDA GPU (docs/training.md, scripts/release_gpu.sh):
# the release experiment's data, loss and optimiser, on trainer=gpu with the paper's batch of 8
# and 100 epochs without the CPU run's time limit. scripts/release_gpu.sh sets
# data.config.num_workers from the machine's cores; conf/resolved/release_gpu.yaml is this
# config resolved, for machines without Hydra (scripts/train_resolved.py).
defaults:
  - release
  - override /trainer: gpu
  - _self_

run_name: release_gpu
data:
  config:
    batch_size: 8
    num_workers: 8
    shuffle_buffer: 100
lit:
  scheduler:
    t_max: null   # the cosine spans the whole run: the Trainer's estimated optimiser steps
callbacks:
  last_checkpoint:
    # at the end of every epoch, as by default (the CPU run's every 500 steps would skip short runs)
    every_n_epochs: 1
    every_n_train_steps: null
trainer:
  max_epochs: 100
  max_steps: -1
  max_time: null
  log_every_n_steps: 50
