# @package _global_
# PointNetGPD baseline (paper VI.A): a small PointNet on the closing-region points of GPG
# candidates, trained on candidates of the YCB scenes labelled by the analytic grasp check.
#   python train.py +experiment=baseline_pointnetgpd
# The checkpoint builds the planner: PointNetGPDPlanner.from_checkpoint(path).
defaults:
  - override /data: candidates
  - override /model: pointnetgpd
  - override /lit: candidates
run_name: baseline_pointnetgpd
data:
  config:
    kind: pointnetgpd
callbacks:
  rerun_predictions: null   # draws GraspNet outputs; not a candidate classifier's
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
