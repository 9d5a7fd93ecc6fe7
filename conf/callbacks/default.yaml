# Order matters: Lightning runs checkpoint callbacks last, in this order, so last.ckpt (written
# second) holds the top-k bookkeeping of the epoch it ends.
model_checkpoint:
  # the best `save_top_k` checkpoints by val/loss (trainer.test uses the best one)
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${run_dir}/checkpoints
  filename: "epoch{epoch:03d}-step{step:06d}"
  monitor: val/loss
  mode: min
  save_top_k: 2
  # last.ckpt comes from last_checkpoint below: ModelCheckpoint's save_last writes only when a
  # top-k checkpoint is saved, so epochs whose val/loss is not in the top k would be lost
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
