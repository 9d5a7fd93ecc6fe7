# Evaluation (evaluate.py -> graspnet2.pipelines.evaluate.run), docs/evaluation.md:
#   python evaluate.py                                 # RAHP + clutter removal, the release planner
#   python evaluate.py +experiment=eval_vgn_pile       # VGN/GIGA protocol
#   python evaluate.py tasks=[clutter] objects=mesh_folder objects.root=/my/meshes   # novel set
# Defaults: config groups first, then this file's own values (_self_); +experiment=eval_* last.
defaults:
  - paths: default
  - gripper: paper
  # the planner under test: cascade (the network re-ranked by its classifier stage, the
  # release planner) | network (the end-to-end network alone) | pointnetgpd | gqcnn | ...
  - grasp_planner: cascade
  - objects: random_urdfs_novel   # the NOVEL object set of clutter removal (never trained on)
  # the clutter-removal protocol (conf/clutter/protocol/): paper | vgn_pile | vgn_packed
  - clutter/protocol: paper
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
  # when none of rahp.datasets holds a dataset (a fresh clone): generate a small labelled test
  # set once at dataset_dir (datagen/generate.py stage=objects then stage=scenes with these
  # overrides: 6 novel random_urdfs objects, which ship with pybullet, planned with 300 grasp
  # points, 3 scenes of 5 views, all in the test split; minutes on one core) and evaluate on it
  # (pipelines/rahp_data.py). A quick check that the pipeline runs, not the benchmark.
  generate_if_missing:
    enabled: true
    dataset_dir: ${paths.output_dir}/rahp_quick/dataset
    run_name: rahp_quick
    overrides: [objects.start=500, objects.limit=6, labelling.num_points=300, num_scenes=3, "scene.split_fractions=[0.0,0.0,1.0]", num_workers=1, rrd_objects=0, rrd_samples=0]
  # at most this many views per dataset (null: all), taken in shard order
  max_views: null
  # the network's category threshold while RAHP sweeps it (its grasps down to this confidence
  # are judged, so the curve is whole); clutter removal executes with the checkpoint's own
  # calibrated threshold. null: the planner's threshold here too
  sweep_threshold: 0.05
  # graspnet2.eval.rahp.matching.RahpConfig
  config: {}
  # overrides of the analytic check (graspnet2.eval.judges.analytic.GraspCheckConfig sections
  # collision / contacts / quality, else the labelling's settings), e.g. the simulator's pad
  # friction and compliant pads: {quality: {mu: 0.5}, contacts: {pad_tolerance_m: 0.003}}
  # (docs/evaluation.md, agreement study); records of another check go to their own file
  check: {}
  # what judges each predicted grasp: analytic (the check above) or sim (the clutter
  # simulator executes it in the view's scene, settled without the tote walls, every grasp
  # from the same state; positive = an object lifted: eval/judges/simulated.py). About 3 s per
  # grasp, so sim judges only the sim.max_grasps most confident grasps of each view
  judge: analytic
  sim:
    max_grasps: 10
    # graspnet2.sim.trial.TrialConfig overrides (drop physics, gripper execution, settling)
    trial: {}

# ---------------------------------------------------------------- simulated clutter removal
clutter:
  # protocol: the clutter/protocol group above (clutter/protocol=vgn_pile); one field with
  # clutter.protocol.KEY=VALUE. Override the protocol's rounds per seed / seeds (null: its own)
  rounds: null
  seeds: null
  # object sets: "known" = what the model trained on, "novel" = the `objects` group above
  known_objects:
    - _target_: graspnet2.objects.RandomUrdfsConfig
      start: 0
      limit: 240
      size_fit: {max_opening_m: "${gripper.max_opening_m}", min_fraction: 0.3, max_fraction: 0.9, seed: 0}
    - {_target_: graspnet2.objects.MeshFolderConfig, root: "${oc.env:GRASPNET2_YCB_ROOT,../shared/ycb}"}
  novel_objects: ${objects}
  # keep only objects the gripper can close on: smallest extent of the oriented bounding box
  # below this fraction of the maximum opening (null: keep all)
  graspable_fraction: 0.9
  # which sets to run: known, novel or both
  sets: [known, novel]
  # graspnet2.sim.clutter_world.ClutterWorldConfig overrides (camera ranges, drop, gripper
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
