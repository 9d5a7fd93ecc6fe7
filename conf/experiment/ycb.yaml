# @package _global_
# Plan the YCB objects shipped next to the repository (../shared/ycb) or your own copy:
#   python datagen/generate.py +experiment=ycb objects.root=/path/to/ycb
defaults:
  - override /objects: mesh_folder
run_name: ycb
objects:
  root: ${oc.env:GRASPNET2_YCB_ROOT,../shared/ycb}
