# Labelled grasp candidates of a sampling baseline (graspnet2.baselines.candidate_data.CandidateDataModule):
# sampled on the observed clouds of a scene dataset with the baseline's sampler, plus the views'
# label grasps, labelled by eval/judges/analytic.py (positive = collision-free and Q_c > 0), cached
# per split and root as an .npz named by a hash of these settings (re-runs skip the labelling;
# a root added to extra_roots reuses the caches of the others).
_target_: graspnet2.baselines.candidate_data.CandidateDataModule
_convert_: all
config:
  _target_: graspnet2.baselines.candidates.CandidateDataConfig
  # a dataset made by `datagen/generate.py stage=scenes` (its _done/settings.json names the
  # object set and labelling settings)
  root: ${paths.output_dir}/ycb/dataset
  extra_roots: []
  kind: pointnetgpd   # or gqcnn (the experiment files set it)
  cache_dir: ${paths.output_dir}/baselines/cache
  # views per split, spread evenly over it
  max_views: {train: 300, val: 60, test: 60}
  candidates_per_view: 64
  include_label_grasps: true
  # a train.py network checkpoint: each view's candidates are then its first proposals_top_k
  # grasps instead of the sampler's (+experiment=cascade_classifier); null: the sampler's
  proposals: null
  proposals_top_k: 32
  batch_size: 64
  num_workers: 0
  # "sampler": class-balanced batches (positives are a few per cent); "none"
  balance: sampler
  seed: 0
  # sampler / feature overrides (graspnet2.baselines GPGConfig, AntipodalConfig,
  # PointCloudFeatureConfig, DepthCropConfig fields); empty = their defaults
  gpg: {}
  antipodal: {}
  point_features: {num_points: 512}
  depth_features: {crop_px: 32, crop_m: 0.096, depth_scale_m: 0.05}
