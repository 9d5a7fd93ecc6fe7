# @package _global_
# Clutter removal with the paper protocol (graspnet2.eval.clutter.PROTOCOLS["paper"]) plus RAHP:
#   python evaluate.py +experiment=eval_paper [grasp_planner=...]
run_name: eval_paper
clutter:
  protocol: paper
