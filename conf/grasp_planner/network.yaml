# The end-to-end network alone (graspnet2.eval.NetworkPlanner around GraspPredictor,
# docs/inference.md); the release planner, evaluate.py's default, is grasp_planner=cascade: this
# network plus its classifier stage. `predictor`: PredictorConfig's own defaults (group
# `predictor`, pipelines/predictor_node.py), the same as GraspPredictor.from_checkpoint(path)
# and `predict.py rerank=none`: what this planner measures is what the API gives. `predictor@grasp_planner.predictor=paper` evaluates the paper's
# post-processing; grasp_planner.predictor.FIELD=VALUE changes one field.
defaults:
  - /predictor@predictor: default
  - _self_

_target_: graspnet2.eval.NetworkPlanner.from_checkpoint
_partial_: true   # built in each evaluation worker
name: graspnet2
# the shipped CPU model; any train.py checkpoint works (its config travels with it)
checkpoint: ${paths.root_dir}/models/graspnet2_cpu.ckpt
trust_checkpoint: false
# torch intra-op threads per planner (one per worker process: rounds run in parallel)
torch_threads: 1
# No departure from them: clutter removal executes with the checkpoint's calibrated threshold
# (scripts/export_checkpoint.py --calibration), as the API and predict.py do; RAHP lowers it
# only while it sweeps (rahp.sweep_threshold in conf/evaluate.yaml).
