# @package _global_
# Distilling the symmetry average into the release network (issue 27: rotation validity 0.80;
# docs/model_card.md, "Distilling the symmetry average"). The shipped network's answer averaged
# over the tote's four turns has more valid rotations than one pass (0.794 against 0.775 on
# the 1,125 test views) and than two (0.782, the predictor's default). A frozen copy of the
# shipped weights gives that four-pass average for every batch, and it becomes a soft target
# of the student's rotation bins beside the labels (graspnet2.lit.DistillConfig). The student
# starts from the same weights at a low rate, so that it keeps what it knows:
#   python train.py +experiment=release_distill init_weights=models/graspnet2_cpu.ckpt
# Resume with ckpt_path=<run>/checkpoints/last.ckpt (no init_weights): the teacher is
# loaded from lit.distill.teacher_checkpoint either way. Inherits release_aug (the turns).
defaults:
  - release_aug
  - _self_

run_name: release_distill
lit:
  optimizer:
    lr: 5.0e-5
  scheduler:
    t_max: 4000
    min_lr: 1.0e-6
  distill:
    weight: 1.0
    teacher_checkpoint: ${paths.root_dir}/models/graspnet2_cpu.ckpt
    passes: 4
trainer:
  max_steps: 4000   # 16k samples; the teacher's four passes cost about half a training step
  val_check_interval: 500
  limit_val_batches: 50
