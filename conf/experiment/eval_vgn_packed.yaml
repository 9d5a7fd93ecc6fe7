# @package _global_
# Clutter removal with the vgn_packed protocol (graspnet2.eval.clutter.PROTOCOLS["vgn_packed"]) plus RAHP:
#   python evaluate.py +experiment=eval_vgn_packed [grasp_planner=...]
run_name: eval_vgn_packed
clutter:
  protocol: vgn_packed
