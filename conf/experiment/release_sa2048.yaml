# @package _global_
# The release model with twice the centroids in its first SA stage at the same reach (2,048 of
# radius 0.1 instead of 1,024), fine-tuned from the shipped weights (issue 27: rotation
# validity 0.80). Every point's features are interpolated from its 3 nearest first-stage
# centroids, so their spacing bounds how finely the rotation head can tell neighbouring points
# apart; the stage's weights do not depend on the number of centroids, so the shipped ones
# load as they are (rotation validity 0.763 on 100 validation views before any step, 0.787
# with 1,024). A finer stage of radius 0.05 learnt more slowly from scratch (docs/model_card.md,
# "A first look at the finer first stage"). It inherits release_aug (the tote's turns):
#   python train.py +experiment=release_sa2048 init_weights=models/graspnet2_cpu.ckpt
defaults:
  - release_aug
  - _self_

run_name: release_sa2048
model:
  backbone:
    sa:
      - {npoint: 2048, radius: 0.1, nsample: 32, mlp: [32, 32, 64]}
      - {npoint: 256, radius: 0.3, nsample: 32, mlp: [64, 64, 128]}
      - {npoint: 64, radius: 0.5, nsample: 32, mlp: [128, 128, 256]}
      - {npoint: 16, radius: 1.0, nsample: 32, mlp: [256, 256, 512]}
lit:
  optimizer:
    lr: 2.0e-4
  scheduler:
    t_max: 8000
trainer:
  max_steps: 8000   # 32k samples, about 1.5 hours at 6 samples/s on two quiet cores
  val_check_interval: 500
  limit_val_batches: 50
