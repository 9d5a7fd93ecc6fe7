# The end-to-end network (graspnet2.eval.NetworkPlanner around GraspPredictor, docs/inference.md)
kind: network
name: graspnet2
# the shipped CPU model; any train.py checkpoint works (its config travels with it)
checkpoint: ${paths.root_dir}/models/graspnet2_cpu.ckpt
trust_checkpoint: false
# torch intra-op threads per planner (one per worker process: rounds run in parallel)
torch_threads: 1
# graspnet2.inference.PredictorConfig overrides (conf/predict.yaml documents each field).
# RAHP sweeps the category threshold itself, so evaluation lowers it to see the whole curve;
# clutter removal executes the best-scored grasp above it.
predictor:
  category_threshold: 0.05
  collision_check: true
  nms: true
  max_candidates: 1024
  # a grasp whose fingers cannot descend 10 mm holds nothing (D_min of IV.A is 20 mm); the
  # paper's inference keeps them (null)
  min_depth_m: 0.01
  # snap n to the cloud's local plane normal (inference/normals.py); false = the regressed n
  refine_normals: true
