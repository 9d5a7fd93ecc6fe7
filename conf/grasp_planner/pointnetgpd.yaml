# The pointnetgpd baseline (graspnet2.baselines.planners, docs/baselines.md): sampled candidates
# scored by a classifier trained with `python train.py +experiment=baseline_pointnetgpd`.
_target_: graspnet2.baselines.planners.PointNetGPDPlanner.from_checkpoint
_partial_: true   # built in each evaluation worker
# the name carries the sample count, so a sweep over num_samples writes one directory each
name: pointnetgpd_n${.num_samples}
# the shipped CPU model (docs/baselines.md: how it was trained); any train.py checkpoint of
# +experiment=baseline_pointnetgpd works (grasp_planner.checkpoint=PATH)
checkpoint: ${paths.root_dir}/models/baselines/pointnetgpd.ckpt
# candidates sampled per call (paper Fig. 6 sweeps this every 500)
num_samples: 500
torch_threads: 1
