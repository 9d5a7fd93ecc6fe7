# Evaluation (evaluate.py -> graspnet2.pipelines.evaluate.run), docs/evaluation.md:
#   python evaluate.py                                 # RAHP + clutter removal, the shipped model
#   python evaluate.py +experiment=eval_vgn_pile       # VGN/GIGA protocol
#   python evaluate.py tasks=[clutter] objects=mesh_folder objects.root=/my/meshes   # novel set
# Defaults: config groups first, then this file's own values (_self_); +experiment=eval_* last.
defaults:
  - paths: default
  - gripper: paper
  - grasp_planner: network   # the planner under test (network | pointnetgpd | gqcnn)
  - objects: random_urdfs_novel   # the NOVEL object set of clutter removal (never trained on)
  - _self_

run_name: evaluate
# which evaluations run: rahp (paper VI.A) and/or clutter (paper VI.B, Table I)
tasks: [rahp, clutter]
seed: 0
# worker processes (0 = all cores); each runs its own planner with grasp_planner.torch_threads
num_workers: 0

# ---------------------------------------------------------------- recall at high precision
rahp:
  # labelled test scenes: dataset directories made by `datagen/generate.py stage=scenes`; the
  # object set, gripper and labelling settings are read from each one's _done/settings.json
  # (give {root: DIR, objects: {root: MESHES}} to point at moved meshes)
  datasets:
    - ${paths.output_dir}/ycb/dataset
    - ${paths.output_dir}/urdf/dataset
  split: test
  # at most this many views per dataset (null: all), taken in shard order
  max_views: null
  # graspnet2.eval.rahp_matching.RahpConfig
  config: {}

# ---------------------------------------------------------------- simulated clutter removal
clutter:
  # protocol preset: paper (6 objects, <= 10 attempts, 20 rounds) | vgn_pile | vgn_packed
  protocol: paper
  # override the preset's rounds per seed / seeds (null: the preset's)
  rounds: null
  seeds: null
  # object sets: "known" = what the model trained on, "novel" = the `objects` group above
  known_objects:
    - kind: random_urdfs
      start: 0
      limit: 240
      size_fit: {max_opening_m: "${gripper.max_opening_m}", min_fraction: 0.3, max_fraction: 0.9, seed: 0}
    - {kind: mesh_folder, root: "${oc.env:GRASPNET2_YCB_ROOT,../shared/ycb}"}
  novel_objects: ${objects}
  # keep only objects the gripper can close on: smallest extent of the oriented bounding box
  # below this fraction of the maximum opening (null: keep all)
  graspable_fraction: 0.9
  # which sets to run: known, novel or both
  sets: [known, novel]
  # graspnet2.sim.clutter.ClutterWorldConfig overrides (camera ranges, drop, gripper
  # execution, observe.noise for depth noise), e.g. world.gripper.finger_force_n=20
  world: {}

# results: a fixed directory per run name and planner, so running the same command again
# RESUMES (finished rounds and views are kept; a changed setting is refused unless overwrite)
out: ${paths.output_dir}/${run_name}/${grasp_planner.name}
overwrite: false

hydra:
  run:
    dir: ${paths.output_dir}/${run_name}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: ${paths.output_dir}/${run_name}_multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
