# @package _global_
# The paper's settings (section V): 20k samples (4000 scenes x 5 cameras, 80 % of scenes for
# training), 8192 points, M = 0.33, 1 mm jitter, SGD with a fixed learning rate of 1e-4,
# momentum 0.9 and weight decay 2e-5 (see docs/training.md for reading "2^-5"), eq. 9 losses.
# The paper trains on YCB; here the default objects are the embedded random_urdfs (override
# objects=mesh_folder objects.root=/path/to/ycb in generate_if_missing.overrides).
#   python train.py +experiment=paper                       # one process
#   python train.py +experiment=paper trainer=ddp trainer.devices=4
run_name: paper
data:
  config:
    root: ${paths.output_dir}/paper/dataset
    batch_size: 8
    num_workers: 2
    preprocess:
      num_points: 8192
      scale_m: 0.33
      jitter_std_m: 0.001
lit:
  optimizer:
    name: sgd
    lr: 1.0e-4
    momentum: 0.9
    weight_decay: 2.0e-5
trainer:
  max_epochs: 100
generate_if_missing:
  run_name: paper
  dataset_dir: ${paths.output_dir}/paper/dataset
  overrides: [objects.limit=null, num_scenes=4000, "scene.split_fractions=[0.75,0.05,0.2]"]
