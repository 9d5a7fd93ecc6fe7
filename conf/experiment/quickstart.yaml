# @package _global_
# A first model on this CPU in about 15 minutes: the quickstart scenes (40 scenes x 5 views of
# 20 embedded random_urdfs objects, generated on the fly when absent), the paper network.
# Departures from the paper, for a short CPU run: Adam at 1e-3 instead of SGD at 1e-4, and
# every grasp-labelled point kept when subsampling to 8192 and positives weighted 100x in the
# category loss (positives are rare here).
#   python train.py +experiment=quickstart
run_name: quickstart
data:
  config:
    root: ${paths.output_dir}/quickstart/dataset
    batch_size: 4
    num_workers: 1
    shuffle_buffer: 50
    preprocess:
      num_points: 8192
      keep_labelled: true
lit:
  loss:
    # positives are ~1 in 400 category-masked points in these scenes (docs/training.md); divide
    # each term by its mask sum, or the rare normal/rotation/score points barely count
    normalization: mask
    category_pos_weight: 100.0
  optimizer:
    name: adam
    lr: 1.0e-3
    weight_decay: 0.0
trainer:
  max_epochs: 4
  log_every_n_steps: 5
generate_if_missing:
  run_name: quickstart
  overrides: [objects.limit=20, num_scenes=40]
