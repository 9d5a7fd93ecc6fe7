# The gqcnn baseline (graspnet2.baselines.planners, docs/baselines.md): sampled candidates
# scored by a classifier trained with `python train.py +experiment=baseline_gqcnn`.
kind: gqcnn
# the name carries the sample count, so a sweep over num_samples writes one directory each
name: gqcnn_n${.num_samples}
checkpoint: ${paths.output_dir}/baselines/gqcnn.ckpt
# candidates sampled per call (paper Fig. 6 sweeps this every 500)
num_samples: 500
torch_threads: 1
