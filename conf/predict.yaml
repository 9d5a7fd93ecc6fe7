# Grasp prediction (predict.py -> graspnet2.pipelines.predict.run), docs/inference.md:
#   python predict.py checkpoint=PATH input=cloud.npy out=DIR
#   python predict.py checkpoint=PATH input=depth.png intrinsics=camera.json out=DIR
# Defaults: config groups first, then this file's own values (_self_). The gripper group is
# unset: the training run's gripper (recorded with the checkpoint) or the paper's is used;
# `gripper=franka_panda` picks another.
defaults:
  - paths: default
  - gripper: null
  - predictor: default   # PredictorConfig's own defaults (see below)
  - rerank: cascade      # the classifier stage (see below); rerank=none: the network's order
  - _self_

# a Lightning checkpoint; its network config comes from hyper_parameters['net_config'] or a
# config.yaml next to it / one folder up (what train.py writes), see docs/inference.md
checkpoint: null
# load with weights_only=False when weights_only loading refuses the file (only for files you trust)
trust_checkpoint: false

# the input: a cloud (.npy (N, 3) | .npz | .ply | .pcd | .xyz, metres, scene frame: ground
# plane z = 0, z up) or a depth image (.png / .tif integer units, .npy float metres or integers)
input: null
# auto (by suffix; .npy by its shape) | cloud | depth
input_type: auto

# camera of a depth image: a JSON file {width, height, fx, fy, cx, cy} (or {width, height, K}),
# or the values below (pixels); a depth image without either is an error
intrinsics: null
camera:
  width: null
  height: null
  fx: null
  fy: null
  cx: null
  cy: null

# graspnet2.inference.DepthInputConfig: paper VI.B pre-processing of sensor data
depth:
  depth_scale_m: 0.001        # metres per unit of an integer image (uint16 millimetres)
  min_depth_m: 0.05
  max_depth_m: 3.0
  voxel_size_m: 0.005         # RANSAC runs on a voxel-downsampled copy
  plane_distance_m: 0.005     # RANSAC inlier distance of the ground plane
  num_iterations: 1000
  seed: 0
  origin: above_plane         # scene origin: centre of what stands on the plane | optical_axis (meets the plane) | centroid
  object_min_height_m: 0.01   # above_plane: points 1 cm ...
  object_max_height_m: 0.5    # ... to 0.5 m above the plane
  min_object_points: 30       # fewer: the optical-axis origin
  crop_half_extent_m: 0.2     # keep |x|, |y| < 0.2 m (paper VI.B 3); null = no crop
  below_plane_m: 0.005        # drop points more than this below the plane

# `predictor`: graspnet2.inference.PredictorConfig, composed from the class itself (group
# `predictor`, pipelines/predictor_node.py) so that the CLI, the Python API and the evaluation
# planner share one set of defaults: `predictor=default` (the best measured: collision filter,
# 10 mm minimum depth, NMS, cloud normals; docs/inference.md) or
# `predictor=paper` (the paper's post-processing). Any field overrides, e.g.
# predictor.category_threshold=0.573 (null: the checkpoint's, else 0.5) predictor.nms=false
# predictor.refine_rotation=true (the opening-vector refinement); `python predict.py --cfg job`
# prints them all.

# `rerank`: the classifier stage of grasp_planner=cascade (conf/rerank/cascade.yaml,
# graspnet2.baselines.cascade.GraspReranker), what evaluate.py measures best: the predictor's
# first rerank.top_k (32) grasps, re-ordered by the classifier, are the ones written;
# `rerank=none` writes all the network's grasps in its own order (predictor.rank_by).

# torch intra-op threads for the network (null: torch's default). On a small shared machine
# one thread is often faster than two (docs/inference.md, bench/inference.py)
torch_threads: null

# outputs: grasps.npz, grasps.json, exports, scene.json, predict.rrd (the cloud and the top
# `rrd_max_grasps` grasps coloured red to green by the key they are ranked by)
out: ${hydra:runtime.output_dir}
rrd_max_grasps: 50
# predict.png: top and side views of the cloud with the `png_max_grasps` best grasps drawn
# (0: no PNG)
png_max_grasps: 10
exports:
  acronym: true               # grasps_acronym.npz: grasps/transforms at the Franka hand base
  graspnet1b: true            # grasps_graspnet1b.npy: graspnetAPI GraspGroup array (K, 17)
  acronym_hand_offset_m: 0.1034

hydra:
  run:
    dir: ${paths.output_dir}/predict/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: ${paths.output_dir}/predict_multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
