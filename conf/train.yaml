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
