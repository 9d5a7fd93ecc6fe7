# @package _global_
# The shipped checkpoint (models/): the paper network trained on this 2-core CPU for a bounded
# time on YCB scenes (../shared/ycb, 27 objects: datagen/generate.py +experiment=ycb, 200
# scenes x 5 views). Short-run departures from the paper as in quickstart.yaml: Adam 1e-3,
# labelled points kept when subsampling, positives weighted 100x, mask-normalised terms.
#   python train.py +experiment=release
run_name: release
data:
  config:
    root: ${paths.output_dir}/ycb/dataset
    batch_size: 4
    num_workers: 1
    shuffle_buffer: 50
    preprocess:
      num_points: 8192
      keep_labelled: true
lit:
  loss:
    normalization: mask
    category_pos_weight: 100.0
  optimizer:
    name: adam
    lr: 1.0e-3
    weight_decay: 0.0
trainer:
  max_epochs: 20
  max_time: "00:00:25:00"
  log_every_n_steps: 10
generate_if_missing:
  enabled: false
