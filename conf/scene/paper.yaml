# The paper's labels (Algorithm 1 as printed): only the visible planned grasp points carry
# grasp labels; no label transfer to the observed points.
defaults:
  - default
  - _self_

transfer:
  enabled: false
grasps:
  # Algorithm 1 as printed: the best-scored free supplementary grasp
  supplementary_order: score
