# @package _global_
# A first model on this CPU in about 15 minutes: the quickstart scenes (40 scenes x 5 views of
# 20 embedded random_urdfs objects, generated on the fly when absent), the paper network.
# Departures from the paper, for a short CPU run: Adam at 1e-3 instead of SGD at 1e-4, and
# mask-normalised loss terms (the datasets' defaults now label every observed point near a
# checked grasp, docs/data.md).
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
    # divide each term by its mask sum, or the normal/rotation/score points (a few % of the
    # cloud) barely count against M = 8192
    normalization: mask
    # with label transfer and labelled-first subsampling about 10 % of the category-masked
    # points of a training sample are positive (2.8 % of a uniformly resampled view), so the
    # plain BCE weight of 1 keeps P_category calibrated (the old 100x compensated ~0.25 %)
    category_pos_weight: 1.0
  optimizer:
    name: adam
    lr: 1.0e-3
    weight_decay: 0.0
trainer:
  max_epochs: 4
  log_every_n_steps: 5
generate_if_missing:
  run_name: quickstart
  dataset_dir: ${paths.output_dir}/quickstart/dataset
  overrides: [objects.limit=20, num_scenes=40]
