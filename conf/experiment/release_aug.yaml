# @package _global_
# The release training's next stage (issue 27, docs/model_card.md): +experiment=release went flat
# from 40k to 250k samples (validation top-5 0.55-0.59, rotation validity 0.63-0.66) while its
# training loss kept falling, 29 passes over the corpus's 8,530 training views: it fit them
# better without predicting new ones better. This stage starts from the release weights and
# shows the network new views of the same scenes, the tote crop's symmetries (quarter turns
# about the vertical and mirrors, data/augment.py: 8 views per view, labels and rotation sets
# turned with the scene), under a new cosine cycle from 3e-4:
#   python train.py +experiment=release_aug init_weights=models/graspnet2_cpu.ckpt
# Its first 3,000 steps on the corpus of 99fabd0 stayed flat (docs/model_card.md, "Where the
# top-5 precision is lost"): the rotation targets held one valid rotation at 74 % of the
# points. Run it on the corpus regenerated with fall-back rotation sets (593f910), which
# replaces the old one at data.config.root / extra_roots.
# Resumable like the release: ckpt_path=models/release_aug_last.ckpt (the committed copy of
# this stage's last.ckpt), without init_weights.
defaults:
  - release
  - _self_

run_name: release_aug
data:
  config:
    preprocess:
      augment_turns: true
lit:
  optimizer:
    lr: 3.0e-4
  scheduler:
    t_max: 25000
trainer:
  max_steps: 25000   # 100k samples, about 4.5 hours at 6.3 samples/s
