# @package _global_
# GQ-CNN baseline (paper VI.A): a small GQ-CNN on top-down depth crops of antipodal candidates
# (the planner refines them with 3 CEM iterations), trained on candidates of the YCB scenes
# labelled by the analytic grasp check.
#   python train.py +experiment=baseline_gqcnn
# The checkpoint builds the planner: GQCNNPlanner.from_checkpoint(path).
defaults:
  - override /data: candidates
  - override /model: gqcnn
  - override /lit: candidates
run_name: baseline_gqcnn
data:
  config:
    kind: gqcnn
callbacks:
  rerun_predictions: null
  # the candidate module's grasp metric (the network's top-5 precision needs per-point labels)
  model_checkpoint:
    monitor: val/ap
    mode: max
trainer:
  max_epochs: 8
  log_every_n_steps: 20
optimized_metric: val/ap
generate_if_missing:
  enabled: false
