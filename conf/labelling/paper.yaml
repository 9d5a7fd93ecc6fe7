# Single-object grasp planning constants, paper IV.A defaults. Lengths in metres.
num_points: 300            # N sampled surface points
num_rotations: 36          # N_r rotations of r about n over half a turn (gripper symmetry)
d_min_m: 0.020             # D_min
supplementary_step_m: 0.001
supplementary_min_depth_m: null   # shallowest fall-back (null: D_min, the paper)
max_supplementary: null   # fall-back depths per major (null: every step, the paper)
max_supplementary_per_object: null   # fall-back candidates per object (null: no bound)
max_majors: null           # plan points in sample order until this many majors (null: all N)
max_candidates: null       # above this many valid (point, rotation) pairs, every s-th rotation
density_kg_m3: 500.0       # 0.5 g/cm^3
torque_scale: null         # null: 1 / (largest distance from the centre of mass to a vertex)
negative_rule: no_force_closure   # or no_valid_rotation (the paper's literal rule)
sweep:
  cell_size_m: 0.001
  margin_m: 0.001
  sample_spacing_m: 0.0015
  max_samples: 200000
  clearance_m: 0.0005       # stop this far before the first touch
contacts:
  rays_along_length: 24     # pad rays along the finger (~2 mm apart)
  rays_along_width: 3
  pad_contacts: false
  pad_tolerance_m: 0.0005   # pad compliance: rays within this of the first hit form the touch patch
quality:
  mu: 0.2
  num_cone_edges: 8
  soft_finger_radius: 0.005
  score_mode: no_torsion
  normalize: true
  require_antipodal: true   # Q_b also needs the hard contacts in force closure (docs/quality.md)
