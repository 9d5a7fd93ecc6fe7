# The label oracle (graspnet2.eval.oracle.LabelOraclePlanner, docs/evaluation.md). PRIVILEGED:
# at every attempt it reads the simulator's true scene (object meshes and current poses) and
# returns Algorithm 1's collision-free label grasps (majors, else their deepest free
# supplementary grasp) best score first: the ceiling of learning from the labels. Clutter removal only (RAHP
# is skipped: the labels would be graded against themselves).
#   python evaluate.py grasp_planner=label_oracle tasks=[clutter]
#   python evaluate.py grasp_planner=label_oracle grasp_planner.labelling.d_min_m=0.02
#   python evaluate.py grasp_planner=label_oracle labelling@grasp_planner.labelling=paper
defaults:
  # label generation of the oracle's grasp databases (single-object planning constants): the
  # project's label settings (conf/labelling/dense.yaml, the datagen default);
  # labelling@grasp_planner.labelling=paper gives the paper's IV.A constants
  - /labelling@labelling: dense
  - _self_

_target_: graspnet2.eval.oracle.LabelOraclePlanner.from_settings
_partial_: true   # built in each evaluation worker
# the name carries D_min and N, so each setting writes its own result directory
name: label_oracle_dmin${.labelling.d_min_m}_n${.labelling.num_points}
# the evaluation's gripper: labels are planned for the gripper that executes them
gripper: ${gripper}
# Algorithm 1's scene check (graspnet2.labelling.scene_grasps.SceneGraspConfig), as conf/scene/
scene_grasps:
  approach_clearance_m: 0.10   # the approach volume behind the grasp pose
  ground_clearance_m: 0.0
  # grow the checked gripper by this on every side: the simulator counts surfaces within 1 mm
  # as touching, so a label that grazes a neighbour stops the approach (docs/evaluation.md)
  margin_m: 0.002
  use_prefilter: true
# databases are planned on demand and cached here (keyed by gripper, labelling config and
# seed, and by each mesh's fingerprint), so reruns and other settings reuse them
cache_dir: ${paths.output_dir}/${run_name}/label_oracle_databases
# base seed of planning (datagen's per-object generators)
seed: ${seed}
# a grasp point ranked first whose object is still there at the next call failed: do not offer
# it again in that round (false: a label that fails without moving anything repeats until the
# round's attempts run out)
skip_failed: true
# the free supplementary grasp that replaces a blocked major: score (Algorithm 1: the best) or
# deepest (shallow fall-backs slide out of the fingers in the simulator: 56.0 % success /
# 79.2 % completion against 50.6 / 76.4 with score, docs/evaluation.md), as the datasets'
# labels (conf/scene/default.yaml)
supplementary_order: deepest
