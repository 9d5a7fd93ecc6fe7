# The label generation settings of the default datasets and experiments: the paper's constants
# (conf/labelling/paper.yaml) with more surface points and a shallower D_min, chosen by
# measurement (docs/data.md: positives per view, planning time; docs/evaluation.md: the label
# oracle's clutter completion). labelling=paper gives the paper's values.
defaults:
  - paper
  - _self_

num_points: 600   # paper: 300
d_min_m: 0.010    # paper: 20 mm; low objects lying flat get no grasp at 20 mm in a pile
# fall-back depths every 2 mm (paper: 1 mm): D_min = 10 mm doubles the depth range, and on thin
# objects (a marker: 541 majors x up to 30 depths) the 1 mm steps alone cost 10+ s per object
supplementary_step_m: 0.002
# at most 12 fall-back depths per major, spread from D_min to the deepest step (paper: every
# step): a small object that fits every rotation (a strawberry: 537 majors x up to 17 depths)
# spent most of its time on fall-backs. 12 plans it in 8.9 CPU s (every step: 10.7 s, load 4)
# and the label oracle removes as many objects as with every step (79.2 %; 8: 77.4 %),
# docs/data.md
max_supplementary: 12
# A work budget for objects that fit the gripper in (nearly) every rotation: when the sweep
# leaves more than 7000 valid (point, rotation) pairs, every point keeps only every s-th
# rotation (s = ceil(valid / 7000): 10-15 degree steps), so every point is still planned; and
# an object's fall-back candidates are bounded to 4000 (the per-major bound drops from 12, at
# least 2). Measured (docs/data.md): the five slowest YCB objects plan 1.7-2.2x faster; a major
# budget (max_majors, fewer points) was as fast but left thin objects without a free label.
max_majors: null
max_candidates: 7000
max_supplementary_per_object: 4000
# The label check chosen by agreement with the calibrated simulated gripper (docs/evaluation.md,
# "The label check chosen by agreement": 3,000+ grasps of four planners and of label
# generation itself, on random_urdfs and YCB): compliant 8 mm pad patches, mu = 0.6 (above the
# simulator's 0.5 pad friction: its pads hold a patch and a squeezed object turns into the
# jaws) and force closure by the soft-finger Ferrari-Canny alone. The paper's check (0.5 mm
# pads, mu = 0.2, hard-contact antipodal test) agreed at kappa 0.02: labelling=paper.
contacts:
  pad_tolerance_m: 0.008
quality:
  mu: 0.6
  require_antipodal: false
