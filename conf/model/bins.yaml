# The paper's network (conf/model/paper.yaml) with a rotation head over bins: the opening
# vector's angle about n in 12 bins of 15 degrees over the half-turn (r and -r are one grasp),
# trained multi-label on every valid rotation of the labels' rotation sets
# (graspnet2.data.rotation_bins; docs/network.md). The data's preprocess.rotation_bins follows
# head.rotation_bins (conf/data/scenes.yaml). model=paper regresses r as the paper does.
defaults:
  - paper
  - _self_

head: {hidden: 128, dropout: 0.5, rotation_bins: 12}
