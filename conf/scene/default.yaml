# Multi-object scenes (paper IV.B, Algorithm 1). Lengths in metres.
drop:                          # graspnet2.sim.DropConfig
  min_objects: 1               # m is drawn uniformly in [min_objects, max_objects] (paper: 1..8)
  max_objects: 8
  tote_size_m: 0.2             # the invisible 200 x 200 mm tote
  wall_height_m: 0.16          # measured: objects rarely bounce out (docs/simulation.md)
grasps:                        # graspnet2.labelling.scene_grasps.SceneGraspConfig
  approach_clearance_m: 0.10   # the gripper's approach volume behind the grasp pose
  ground_clearance_m: 0.0
  use_prefilter: true
  # the free supplementary grasp that replaces a blocked major: "deepest" (shallow 10-15 mm
  # fall-backs pass the analytic check but slide out of the simulated fingers: the label
  # oracle lifts 56 % of its attempts with this order, 51 % with Algorithm 1's best-scored
  # "score", docs/evaluation.md); conf/scene/paper.yaml keeps "score"
  supplementary_order: deepest
label_radius_m: 0.001          # R: kd-tree radius for adding grasp points (paper: 1 mm)
split_fractions: [0.8, 0.1, 0.1]   # train / val / test share of SCENES (paper: 80 % / 20 % test)
# Label transfer (graspnet2.labelling.label_transfer, docs/data.md): each observed object point
# takes the grasp of the nearest planned positive of the same object within radius_factor x
# the labelling's sample spacing when the normals agree, re-anchored at the point and kept only
# if it passes the labels' analytic check. enabled: false gives the paper's labels.
transfer:
  enabled: true
  radius_factor: 0.5
  min_radius_m: 0.0015
  max_radius_m: 0.004
  max_normal_angle_deg: 20.0
  check: true
  max_checks_per_view: 1000   # bounds labelling time (~1.2 ms per check, mostly Ferrari-Canny)
  surface_samples: 20000
  # a supplementary fall-back (most of a pile's positives) keeps every rotation of its major's
  # set that passes the analytic check at the fall-back's depth, not its own rotation alone:
  # the rotation-bin targets then hold every valid rotation (docs/model_card.md)
  fallback_rotations: true
