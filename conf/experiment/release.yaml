# @package _global_
# The release training (issue 27, docs/model_card.md): the network trained long and quietly on
# the corpus of scripts/make_corpus.sh (random_urdfs 0-499 and YCB scenes with the labels of the
# agreed check, every valid rotation kept), 250k samples under a cosine-decaying learning rate,
# resumable across sessions:
#   python train.py +experiment=release                                       # a fresh start
#   python train.py +experiment=release ckpt_path=models/release_last.ckpt    # go on from the repo
# The head is the one the equal-budget study chose (conf/experiment/study.yaml: rotation bins
# over every valid rotation; docs/model_card.md, "Learning efficiency"). The checkpoint that is
# kept is the best by val/top5_precision (a grasp metric), never the loss.
defaults:
  - override /model: bins
  - _self_

run_name: release
data:
  config:
    root: ${paths.output_dir}/urdf/dataset
    extra_roots:
      - ${paths.output_dir}/ycb/dataset
    batch_size: 4
    num_workers: 1
    shuffle_buffer: 50
    preprocess:
      num_points: 8192
      keep_labelled: true
lit:
  loss:
    # divide each term by its mask sum (normal/rotation/score points are a few % of the cloud)
    normalization: mask
    # ~10 % of the category-masked training points are positive with label transfer and
    # labelled-first subsampling: the plain BCE weight keeps P_category calibrated
    category_pos_weight: 1.0
  optimizer:
    name: adam
    lr: 1.0e-3
    weight_decay: 0.0
  scheduler:
    # 1e-3 decaying to 1e-5 over the whole run: 62,500 steps of 4 samples = 250k samples (the
    # peers' 256k-460k frame-passes); at 6.3 samples/s on two cores that is about 11 hours
    name: cosine
    interval: step
    t_max: 62500
    min_lr: 1.0e-5
trainer:
  max_epochs: 1000   # never reached: max_steps ends the run (2,430 steps per corpus epoch)
  max_steps: 62500
  # no time limit: a session stops it and the next resumes from last.ckpt
  max_time: null
  log_every_n_steps: 50
  # validation (the checkpoint choice) every 1,000 training batches, on 100 validation batches
  val_check_interval: 1000
  limit_val_batches: 100
  check_val_every_n_epoch: null
callbacks:
  model_checkpoint:
    save_top_k: 1
  last_checkpoint:
    # last.ckpt every 500 steps (about 5 minutes), not only at the end of a corpus epoch
    # (about 26 minutes): an interrupted session loses at most those 5 minutes
    every_n_epochs: null
    every_n_train_steps: 500
generate_if_missing:
  enabled: false
