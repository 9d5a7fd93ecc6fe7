# @package _global_
# Clutter removal with the vgn_packed protocol (conf/clutter/protocol/vgn_packed.yaml) plus RAHP:
#   python evaluate.py +experiment=eval_vgn_packed [grasp_planner=...]
defaults:
  - override /clutter/protocol: vgn_packed

run_name: eval_vgn_packed
