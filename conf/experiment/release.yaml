# @package _global_
# The shipped checkpoint (models/): the paper network trained on this 2-core CPU for a bounded
# time on random_urdfs scenes AND YCB scenes, each dataset keeping its own split by scene:
#   python datagen/generate.py run_name=urdf stage=objects objects.limit=240
#   python datagen/generate.py run_name=urdf stage=scenes num_scenes=200
#   python datagen/generate.py +experiment=ycb stage=objects
#   python datagen/generate.py +experiment=ycb stage=scenes num_scenes=200
#   python train.py +experiment=release
# Short-run departures from the paper as in quickstart.yaml: Adam 1e-3, mask-normalised terms;
# the data are the label-transfer datasets of docs/data.md (docs/model_card.md).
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
trainer:
  max_epochs: 100
  max_time: "00:01:40:00"
  log_every_n_steps: 20
generate_if_missing:
  enabled: false
