# Order matters: Lightning runs checkpoint callbacks last, in this order, so last.ckpt (written
# second) holds the top-k bookkeeping of the epoch it ends.
model_checkpoint:
  # the best `save_top_k` checkpoints by a grasp metric, not the loss (trainer.test uses the
  # best one): the precision of each validation cloud's 5 best labelled points as the planner
  # ranks them (rank_by=confidence, its default: P_category x the chosen rotation bin's
  # probability; = P_category for a regressed r; graspnet2.lit.metrics.top_k_precision). A
  # lower loss is not a better grasper: the loss weighs every labelled point, a planner
  # executes a view's few best.
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${run_dir}/checkpoints
  filename: "epoch{epoch:03d}-step{step:06d}"
  monitor: val/top5_precision_by_confidence
  mode: max
  save_top_k: 2
  # last.ckpt comes from last_checkpoint below: ModelCheckpoint's save_last writes only when a
  # top-k checkpoint is saved, so epochs not in the top k would be lost
  save_last: false
  auto_insert_metric_name: false
last_checkpoint:
  # checkpoints/last.ckpt at the end of EVERY training epoch: what ckpt_path=last resumes from
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${run_dir}/checkpoints
  filename: last
  monitor: null
  save_top_k: 1
  every_n_epochs: 1
  save_on_train_epoch_end: true
  enable_version_counter: false
rng_state:
  # the global random states travel in every checkpoint: a resumed run equals an uninterrupted one
  _target_: graspnet2.lit.callbacks.RngStateCheckpoint
rerun_predictions:
  _target_: graspnet2.vis.rerun_callback.RerunPredictionCallback
  out_dir: ${run_dir}/rerun
  num_samples: 2
  max_grasps: 60
  every_n_epochs: 1
lr_monitor:
  _target_: lightning.pytorch.callbacks.LearningRateMonitor
  logging_interval: epoch
throughput:
  # train/samples_per_sec, train/samples (seen in this fit) and train/time in the csv log: the
  # samples/s and samples seen of docs/model_card.md
  _target_: graspnet2.lit.callbacks.SampleThroughput
