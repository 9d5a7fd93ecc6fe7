# @package _global_
# Clutter removal with the vgn_pile protocol (conf/clutter/protocol/vgn_pile.yaml) plus RAHP:
#   python evaluate.py +experiment=eval_vgn_pile [grasp_planner=...]
defaults:
  - override /clutter/protocol: vgn_pile

run_name: eval_vgn_pile
