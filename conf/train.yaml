# Training (train.py -> graspnet2.pipelines.train.run). Defaults: config groups first, then this
# file's own values (_self_); `+experiment=NAME` (conf/experiment/, overrides only) goes last.
defaults:
  - paths: default
  - data: scenes        # the streaming SceneDataModule (docs/data.md)
  - model: paper        # the paper's exact PointNet++ SA/FP stack (docs/network.md)
  - lit: default        # multi-mask loss + optimiser of the LightningModule (docs/training.md)
  - trainer: cpu        # lightning.Trainer; trainer=ddp for data-parallel processes
  - callbacks: default  # checkpoints, rerun .rrd of validation predictions, progress
  - logger: csv
  - gripper: paper
  - _self_

run_name: train
seed: 0
# resume: a checkpoint path, or "last" for <run_dir>/checkpoints/last.ckpt
ckpt_path: null
# run the test split after fitting (when test shards exist)
test: true
# the metric a sweep optimises (returned by run(cfg))
optimized_metric: val/loss

# Compute the network's neighbourhood indices (FPS, ball query, 3-NN: they depend only on the
# points) in the DataLoader workers and pass them with each batch; the network's output is the
# same (docs/training.md).
precompute_neighbourhoods: true
# Process settings (graspnet2.runtime.RuntimeConfig, docs/training.md):
runtime:
  # torch intra-op threads; null = torch's default (one per core)
  torch_threads: null
  # glibc reuses freed memory instead of unmapping it (CPU training about 15 % faster)
  retain_freed_memory: true
  # "fast" (default) or "reference": the training code before issue 12, for comparisons
  train_path: fast

# When the dataset directory has no shards: generate it first with the data-generation app
# (stage=objects then stage=scenes on the embedded objects), with these overrides.
generate_if_missing:
  enabled: true
  run_name: ${run_name}
  overrides: [objects.limit=20, num_scenes=40]

run_dir: ${hydra:runtime.output_dir}
hydra:
  run:
    dir: ${paths.output_dir}/${run_name}/runs/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: ${paths.output_dir}/${run_name}/multiruns/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
