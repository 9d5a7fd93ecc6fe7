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
# A work budget for objects that fit the gripper in (nearly) every rotation: their points are
# planned in sample order until 250 majors are found (the rest are left unlabelled, neither
# positive nor negative), and their fall-back candidates are bounded to 2000 per object (the
# per-major bound drops, at least 2). A strawberry then plans 280 points (250 majors) in
# 7.0 CPU s instead of 600 points (537 majors) in 18.3 s, on the same loaded machine
# (docs/data.md). Objects with fewer majors are planned exactly as before.
max_majors: 250
max_supplementary_per_object: 2000
