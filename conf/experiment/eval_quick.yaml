# @package _global_
# A few minutes on a laptop CPU: RAHP on 20 test views per dataset and 5 clutter rounds of the
# paper protocol per object set. The numbers are indicative only (small samples).
#   python evaluate.py +experiment=eval_quick
run_name: eval_quick
rahp:
  max_views: 20
clutter:
  protocol: paper
  rounds: 5
