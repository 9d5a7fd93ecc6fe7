model_checkpoint:
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${run_dir}/checkpoints
  filename: "epoch{epoch:03d}-step{step:06d}"
  monitor: val/loss
  mode: min
  save_top_k: 2
  save_last: true
  auto_insert_metric_name: false
rerun_predictions:
  _target_: graspnet2.vis.rerun_callback.RerunPredictionCallback
  out_dir: ${run_dir}/rerun
  num_samples: 2
  max_grasps: 60
  every_n_epochs: 1
lr_monitor:
  _target_: lightning.pytorch.callbacks.LearningRateMonitor
  logging_interval: epoch
