# Two stages (graspnet2.baselines.cascade.CascadePlanner, docs/baselines.md): the end-to-end
# network's first top_k grasps (as grasp_planner=network gives them: the predictor group's
# defaults and the checkpoint's calibrated threshold), re-ranked by
# P_classifier ** classifier_weight x the network's own key. The classifier is a PointNet on the
# points in and around each grasp's closing region, trained on the network's own first 32
# grasps per view labelled by the analytic check (+experiment=cascade_classifier,
# models/baselines/cascade_classifier.ckpt); classifier_checkpoint=models/baselines/pointnetgpd.ckpt
# is the PointNetGPD-style baseline's, trained on GPG samples (its first 5: 0.77 under the check
# on 400 test views, against 0.75 for the network alone). The weight, 16 (nearly the classifier
# alone), ties with 8 on the validation views (docs/baselines.md, "Cascade").
defaults:
  - /predictor@predictor: default
  - _self_

_target_: graspnet2.baselines.cascade.CascadePlanner.from_checkpoints
_partial_: true   # built in each evaluation worker
name: graspnet2_cascade_k${.top_k}_w${.classifier_weight}
checkpoint: ${paths.root_dir}/models/graspnet2_cpu.ckpt
trust_checkpoint: false
classifier_checkpoint: ${paths.root_dir}/models/baselines/cascade_classifier.ckpt
top_k: 32
classifier_weight: 16.0
torch_threads: 1
