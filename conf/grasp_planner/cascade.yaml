# Two stages (graspnet2.baselines.cascade.CascadePlanner, docs/baselines.md): the end-to-end
# network's first top_k grasps (as grasp_planner=network gives them: the predictor group's
# defaults and the checkpoint's calibrated threshold), re-ranked by
# P_classifier ** classifier_weight x the network's own key, the classifier being the
# PointNetGPD-style baseline's (it reads the points between the fingers of each grasp).
defaults:
  - /predictor@predictor: default
  - _self_

_target_: graspnet2.baselines.cascade.CascadePlanner.from_checkpoints
_partial_: true   # built in each evaluation worker
name: graspnet2_cascade_k${.top_k}_w${.classifier_weight}
checkpoint: ${paths.root_dir}/models/graspnet2_cpu.ckpt
trust_checkpoint: false
classifier_checkpoint: ${paths.root_dir}/models/baselines/pointnetgpd.ckpt
top_k: 32
classifier_weight: 1.0
torch_threads: 1
