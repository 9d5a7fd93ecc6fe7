# @package _global_
# Clutter removal with the paper protocol (conf/clutter/protocol/paper.yaml) plus RAHP:
#   python evaluate.py +experiment=eval_paper [grasp_planner=...]
defaults:
  - override /clutter/protocol: paper

run_name: eval_paper
