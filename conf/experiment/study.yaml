# @package _global_
# The equal-budget study of issue 27 (docs/model_card.md, "Learning efficiency"): the same
# corpus (scripts/make_corpus.sh), the same wall-clock budget and optimiser for every
# configuration, one run at a time on a quiet machine (a sequential multirun):
#   python train.py -m +experiment=study model=paper,bins
#   python train.py -m +experiment=study model=bins data.config.preprocess.num_points=4096
# Each run reports samples/s (csv: throughput), test/rotation_valid and test/top5_precision of
# its best checkpoint by val/top5_precision; scripts/budget_study.py adds 10 clutter rounds.
run_name: study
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
      # bin targets for every configuration, so the regressed r's rotation validity is
      # measured on the same bins as the bin head's (the regression loss ignores them)
      rotation_bins: 12
lit:
  loss:
    normalization: mask
    category_pos_weight: 1.0
  optimizer:
    name: adam
    lr: 1.0e-3
    weight_decay: 0.0
trainer:
  max_epochs: 1000
  max_time: "00:01:00:00"
  log_every_n_steps: 20
  # validation (the checkpoint choice) every 500 training batches (2,000 samples), on 100
  # validation batches, rather than once per corpus epoch (about 25 minutes at 6.6 samples/s)
  val_check_interval: 500
  limit_val_batches: 100
  # the test of each run's best checkpoint on 400 test views (of 1,125), so that the three runs'
  # tests take minutes rather than a quarter of an hour each
  limit_test_batches: 100
  check_val_every_n_epoch: null
callbacks:
  model_checkpoint:
    save_top_k: 1   # the one best by val/top5_precision: what scripts/budget_study.sh evaluates
generate_if_missing:
  enabled: false
