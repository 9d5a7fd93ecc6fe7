# Scene dataset DataModule (graspnet2.data.datamodule, docs/data.md): streams the tar shards
# `{split}-NNNNNN.tar` of `root` (written by the scene stage of datagen/generate.py) through the
# paper's preprocessing (section V). Only pipelines/ instantiate this; the library receives the
# typed SceneDataConfig / PreprocessConfig.
_target_: graspnet2.data.datamodule.SceneDataModule
config:
  _target_: graspnet2.data.datamodule.SceneDataConfig
  # dataset directory holding train-/val-/test-NNNNNN.tar and dataset.json
  root: ${paths.output_dir}/scenes/dataset
  # more dataset directories read together with root, each keeping its own train/val/test
  # split (e.g. random_urdfs and YCB scenes in one run)
  extra_roots: []
  # samples per batch on EACH rank (the effective batch is batch_size x devices)
  batch_size: 8
  # DataLoader worker processes per rank; shards are dealt out per rank, then per worker, so
  # use at least ranks x workers shards per split (a multiple of it reads every sample)
  num_workers: 2
  # training samples held per worker for shuffling (about 0.6 MB each at 8192 points);
  # shards are shuffled too. Validation and test are never shuffled.
  shuffle_buffer: 100
  # seeds the shard order (seed + epoch), the sample buffer, resampling and jitter
  seed: 0
  # "raise" on a corrupt or truncated shard, or "warn" to log it and skip the bad part
  on_error: raise
  # pin batches in page-locked memory when CUDA is available
  pin_memory: true
  preprocess:
    _target_: graspnet2.data.transforms.PreprocessConfig
    # points per sample after resampling (paper: 8192)
    num_points: 8192
    # M, metres per unit: points = (points_world - mean) / M (paper: 0.33)
    scale_m: 0.33
    # training-only Gaussian jitter, metres before scaling (paper: 1 mm)
    jitter_std_m: 0.001
    # subtract the cloud's mean before scaling (paper: yes)
    center: true
    # training subsampling keeps category positives first, then the other grasp-labelled points,
    # then the rest (validation/test stay uniform); false: the paper's uniform resampling
    keep_labelled: true
    # side of the square xy window the clouds span (the tote crop, camera.observe.tote_size_m):
    # recorded in the checkpoint; inference feeds wider clouds to the network in windows of it
    window_m: 0.2
    # rotation-bin targets for a head that classifies bins: follows model.head.rotation_bins
    # (conf/model/bins.yaml; null for the paper's regressed r, and outside training)
    rotation_bins: ${oc.select:model.head.rotation_bins,null}
    # training only: a random quarter turn about the vertical axis and mirror per sample, the
    # labels turned with it (data/augment.py: 8 views per stored view); the paper has none
    augment_turns: false
