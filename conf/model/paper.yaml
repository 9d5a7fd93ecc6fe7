# The paper's network (Ni et al. 2020, V). Radii are in the scaled frame (metres / M, M = 0.33).
# SA(K, r, [l1..ld]): K FPS centroids, the nsample nearest points within r, a shared MLP, max-pool.
# FP(l1..ld): 3-NN inverse-distance interpolation, skip concat, shared MLP. FP stages run
# coarsest first; their count equals the SA count so the output has one feature per point.
# nsample is not in the paper: 32 per ball, as in PointNet++ semantic segmentation and
# Contact-GraspNet's single-scale stages.
# Read by graspnet2.nn.GraspNetConfig.from_dict; unknown keys are errors.
_target_: graspnet2.nn.GraspNet.from_spec   # backbone and head below, as plain values
backbone:
  sa:
    - {npoint: 1024, radius: 0.1, nsample: 32, mlp: [32, 32, 64]}
    - {npoint: 256, radius: 0.3, nsample: 32, mlp: [64, 64, 128]}
    - {npoint: 64, radius: 0.5, nsample: 32, mlp: [128, 128, 256]}
    - {npoint: 16, radius: 1.0, nsample: 32, mlp: [256, 256, 512]}
  fp:
    - {mlp: [256, 256]}
    - {mlp: [256, 256]}
    - {mlp: [256, 128]}
    - {mlp: [128, 128, 128]}
# Two 1-D convolutions: Conv1d(128 -> hidden) + BN + ReLU + dropout, Conv1d(hidden -> 9).
head: {hidden: 128, dropout: 0.5}
