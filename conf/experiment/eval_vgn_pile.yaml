# @package _global_
# Clutter removal with the vgn_pile protocol (graspnet2.eval.clutter.PROTOCOLS["vgn_pile"]) plus RAHP:
#   python evaluate.py +experiment=eval_vgn_pile [grasp_planner=...]
run_name: eval_vgn_pile
clutter:
  protocol: vgn_pile
