# @package _global_
# A few minutes on a laptop CPU: RAHP on 20 test views per dataset (the quickstart scenes of
# `make quickstart` included, so this runs right after it) and 5 clutter rounds of the paper
# protocol per object set. The numbers are indicative only (small samples).
#   python evaluate.py +experiment=eval_quick
run_name: eval_quick
rahp:
  max_views: 20
  datasets:
    - ${paths.output_dir}/quickstart/dataset
    - ${paths.output_dir}/ycb/dataset
    - ${paths.output_dir}/urdf/dataset
defaults:
  - override /clutter/protocol: paper

clutter:
  rounds: 5
