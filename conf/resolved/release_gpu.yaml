# GENERATED, do not edit: conf/experiment/release_gpu.yaml resolved for machines without Hydra
# (scripts/train_resolved.py; tests/integration/test_train_gpu_recipe.py keeps it in sync). Regenerate:
#   python train.py +experiment=release_gpu paths.output_dir=outputs paths.root_dir=. \
#     run_dir=outputs/release_gpu/run --cfg job --resolve > conf/resolved/release_gpu.yaml
paths:
  output_dir: outputs
  root_dir: .
data:
  _target_: graspnet2.data.datamodule.SceneDataModule
  config:
    _target_: graspnet2.data.datamodule.SceneDataConfig
    root: outputs/urdf/dataset
    extra_roots:
    - outputs/ycb/dataset
    batch_size: 8
    num_workers: 8
    shuffle_buffer: 100
    seed: 0
    on_error: raise
    pin_memory: true
    preprocess:
      _target_: graspnet2.data.transforms.PreprocessConfig
      num_points: 8192
      scale_m: 0.33
      jitter_std_m: 0.001
      center: true
      keep_labelled: true
      window_m: 0.2
      rotation_bins: 12
      augment_turns: false
model:
  _target_: graspnet2.nn.GraspNet.from_spec
  backbone:
    sa:
    - npoint: 1024
      radius: 0.1
      nsample: 32
      mlp:
      - 32
      - 32
      - 64
    - npoint: 256
      radius: 0.3
      nsample: 32
      mlp:
      - 64
      - 64
      - 128
    - npoint: 64
      radius: 0.5
      nsample: 32
      mlp:
      - 128
      - 128
      - 256
    - npoint: 16
      radius: 1.0
      nsample: 32
      mlp:
      - 256
      - 256
      - 512
    fp:
    - mlp:
      - 256
      - 256
    - mlp:
      - 256
      - 256
    - mlp:
      - 256
      - 128
    - mlp:
      - 128
      - 128
      - 128
  head:
    hidden: 128
    dropout: 0.5
    rotation_bins: 12
lit:
  _target_: graspnet2.lit.GraspLitModule
  loss:
    category_loss: bce
    normalization: mask
    mask_floor: 1.0
    eps: 1.0e-06
    category_pos_weight: 1.0
    rotation_bins_loss: bce
    weights:
      score: 1.0
      category: 1.0
      normal: 1.0
      rotation: 1.0
  optimizer:
    name: adam
    lr: 0.001
    momentum: 0.9
    weight_decay: 0.0
    betas:
    - 0.9
    - 0.999
    nesterov: false
  scheduler:
    name: cosine
    interval: step
    t_max: null
    min_lr: 1.0e-05
  category_threshold: 0.5
  distill:
    weight: 0.0
    teacher_checkpoint: null
    passes: 4
    min_teacher_prob: 0.05
trainer:
  _target_: lightning.Trainer
  accelerator: gpu
  devices: 1
  max_epochs: 100
  max_steps: -1
  log_every_n_steps: 50
  check_val_every_n_epoch: null
  gradient_clip_val: null
  deterministic: false
  default_root_dir: outputs/release_gpu/run
  precision: 32-true
  max_time: null
  val_check_interval: 1000
  limit_val_batches: 100
callbacks:
  model_checkpoint:
    _target_: lightning.pytorch.callbacks.ModelCheckpoint
    dirpath: outputs/release_gpu/run/checkpoints
    filename: epoch{epoch:03d}-step{step:06d}
    monitor: val/top5_precision_by_confidence
    mode: max
    save_top_k: 1
    save_last: false
    auto_insert_metric_name: false
  last_checkpoint:
    _target_: lightning.pytorch.callbacks.ModelCheckpoint
    dirpath: outputs/release_gpu/run/checkpoints
    filename: last
    monitor: null
    save_top_k: 1
    every_n_epochs: 1
    save_on_train_epoch_end: true
    enable_version_counter: false
    every_n_train_steps: null
  rng_state:
    _target_: graspnet2.lit.callbacks.RngStateCheckpoint
  rerun_predictions:
    _target_: graspnet2.vis.rerun_callback.RerunPredictionCallback
    out_dir: outputs/release_gpu/run/rerun
    num_samples: 2
    max_grasps: 60
    every_n_epochs: 1
  lr_monitor:
    _target_: lightning.pytorch.callbacks.LearningRateMonitor
    logging_interval: epoch
  throughput:
    _target_: graspnet2.lit.callbacks.SampleThroughput
logger:
  csv:
    _target_: lightning.pytorch.loggers.CSVLogger
    save_dir: outputs/release_gpu/run
    name: csv
gripper:
  name: paper_lowcost_60mm
  max_opening_m: 0.06
  finger_length_m: 0.045
  finger_width_m: 0.02
  finger_thickness_m: 0.008
  palm_thickness_m: 0.02
  palm_width_m: 0.03
  palm_length_m: null
  max_grip_force_n: 40.0
run_name: release_gpu
seed: 0
ckpt_path: null
init_weights: null
test: true
optimized_metric: val/top5_precision_by_confidence
precompute_neighbourhoods: true
runtime:
  torch_threads: null
  retain_freed_memory: true
  train_path: fast
generate_if_missing:
  enabled: false
  dataset_dir: outputs/scenes/dataset
  run_name: release_gpu
  overrides:
  - objects.limit=20
  - num_scenes=40
run_dir: outputs/release_gpu/run
