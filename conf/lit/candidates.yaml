# Binary candidate classification of the sampling baselines (graspnet2.baselines.training.
# CandidateLitModule): BCE from the logits, accuracy / precision / recall / AP. pipelines/train.py
# instantiates this node (it has a _target_) with net = the model group.
_target_: graspnet2.baselines.training.CandidateLitModule
optimizer:
  # graspnet2.lit.OptimizerConfig fields (Adam: PointNetGPD and GQ-CNN both train with
  # Adam-like optimisers; a short CPU run needs it)
  name: adam
  lr: 1.0e-3
  weight_decay: 0.0
# weight of positives in the BCE; keep 1 with the class-balanced sampler of the data group
pos_weight: 1.0
threshold: 0.5
