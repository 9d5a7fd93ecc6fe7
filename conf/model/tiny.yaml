# A tiny network for tests and smoke runs: 2 SA + 2 FP stages, small widths, few points
# (inputs need at least 64 points). Same structure as paper.yaml.
_target_: graspnet2.nn.GraspNet.from_spec   # backbone and head below, as plain values
backbone:
  sa:
    - {npoint: 64, radius: 0.2, nsample: 8, mlp: [8, 16]}
    - {npoint: 16, radius: 0.5, nsample: 8, mlp: [16, 32]}
  fp:
    - {mlp: [32]}
    - {mlp: [16, 16]}
head: {hidden: 16, dropout: 0.0}
