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
# resume: "last" continues the newest run of this run_name IN ITS OWN FOLDER from its
# checkpoints/last.ckpt (written at the end of every epoch); a checkpoint path starts a new run
# folder from that checkpoint
ckpt_path: null
# fine-tune: a checkpoint (train.py's or a release export) whose network weights start this
# run, with a new optimiser, schedule and step count (exclusive with ckpt_path)
init_weights: null
# run the test split after fitting (when test shards exist)
test: true
# the metric a sweep optimises, returned by run(cfg) (maximise: the checkpoints' grasp metric,
# the 5 best points as the planner ranks them)
optimized_metric: val/top5_precision_by_confidence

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
  # "fast" (default) or "reference": the first training code, for comparisons
  train_path: fast

# When the dataset directory has no shards: generate it first with the data-generation app
# (stage=objects then stage=scenes on the embedded objects), with these overrides. Only the
# directory `dataset_dir` is ever generated: a data.config.root anywhere else that holds no
# shards (a typo, a moved dataset) is an error naming it, not a new dataset at that path.
generate_if_missing:
  enabled: true
  dataset_dir: ${paths.output_dir}/scenes/dataset
  run_name: ${run_name}
  overrides: [objects.limit=20, num_scenes=40]

run_dir: ${hydra:runtime.output_dir}
hydra:
  run:
    # a new folder per run, except that ckpt_path=last reuses the folder of the run it resumes
    dir: ${training_run_dir:${paths.output_dir}/${run_name}/runs,${ckpt_path},${now:%Y-%m-%d_%H-%M-%S}}
  sweep:
    dir: ${paths.output_dir}/${run_name}/multiruns/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  # a resume keeps the first run's .hydra/ files and adds its own under .hydra/resumed-<time>
  output_subdir: ${hydra_output_subdir:${ckpt_path},${now:%Y-%m-%d_%H-%M-%S}}
  job:
    chdir: false
