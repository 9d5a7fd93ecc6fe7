# @package _global_
# A fine-tuning of the release model with the rotation term weighted up (issue 27: rotation
# validity 0.80). Rotation validity stays at 0.78 on the training views as on the validation
# ones, so the rotation head underfits rather than overfits; its labels are smooth (a point's
# nearest labelled neighbour's choice of bin is valid at the point 97 % of the time, docs/
# model_card.md "Rotation validity"), so the term's share of the gradient is the lever left.
#   python train.py +experiment=release_rot init_weights=models/graspnet2_cpu.ckpt
defaults:
  - release
  - _self_

run_name: release_rot
lit:
  loss:
    weights: {score: 1.0, category: 1.0, normal: 1.0, rotation: 4.0}
  optimizer:
    lr: 1.0e-4
  scheduler:
    t_max: 6000
trainer:
  max_steps: 6000   # 24k samples, about an hour at 6.6 samples/s on two quiet cores
  val_check_interval: 500
  limit_val_batches: 50
