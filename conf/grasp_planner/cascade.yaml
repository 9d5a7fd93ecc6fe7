# Two stages (graspnet2.baselines.cascade.CascadePlanner, docs/baselines.md): the end-to-end
# network's grasps (as grasp_planner=network gives them: the predictor group's defaults and the
# checkpoint's calibrated threshold), the first rerank.top_k of them re-ranked by the classifier
# stage of conf/rerank/cascade.yaml, the same stage predict.py applies.
# rerank.classifier_checkpoint=models/baselines/pointnetgpd.ckpt judges with the
# PointNetGPD-style baseline's classifier, trained on GPG samples (its first 5: 0.77 under the
# check on 400 test views, against 0.75 for the network alone).
defaults:
  - /predictor@predictor: default
  - /rerank@rerank: cascade
  - _self_

_target_: graspnet2.baselines.cascade.CascadePlanner.from_checkpoints
_partial_: true   # built in each evaluation worker
# oc.select: a stage without these (rerank@grasp_planner.rerank=none) is refused with a
# message by the planner, not by this name
name: graspnet2_cascade_k${oc.select:.rerank.top_k,none}_w${oc.select:.rerank.classifier_weight,none}
checkpoint: ${paths.root_dir}/models/graspnet2_cpu.ckpt
trust_checkpoint: false
torch_threads: 1
