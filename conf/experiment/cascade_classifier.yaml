# @package _global_
# The cascade's classifier (grasp_planner=cascade, baselines/cascade.py) trained on what it
# judges: the shipped network's first 32 grasps on each view of the random_urdfs corpus (not the
# GPG samples of +experiment=baseline_pointnetgpd), labelled by the analytic check, so that it
# learns where the network's own proposals fail the check.
#   python train.py +experiment=cascade_classifier
#   python scripts/export_baseline.py outputs/cascade_classifier/runs/<time> models/baselines/cascade_classifier.ckpt
# The candidates of each split are cached (outputs/baselines/cache); build the splits in
# parallel first with `python scripts/build_candidates.py +experiment=cascade_classifier +build_split=train`
# (and val, test) where there are cores to spare.
defaults:
  - baseline_pointnetgpd
  - _self_

run_name: cascade_classifier
data:
  config:
    root: ${paths.output_dir}/urdf/dataset
    proposals: ${paths.root_dir}/models/graspnet2_cpu.ckpt
    proposals_top_k: 32
    # the label grasps (all positive, at label rotations) are not what the network proposes
    include_label_grasps: false
    max_views: {train: 2000, val: 200, test: 400}
    # the box reaches 2 cm past the closing region: most of the network's rejected grasps
    # collide with a finger or the palm, outside it (PointCloudFeatureConfig.context_m)
    point_features: {num_points: 512, context_m: 0.02}
test: false
trainer:
  max_epochs: 30
