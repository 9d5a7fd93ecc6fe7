# PointNetGPD's classifier, CPU-sized (graspnet2.baselines.networks.PointNetClassifier): shared MLP
# 3 -> 64 -> 128 -> 256, max-pool, 256 -> 128 -> 1 (PointNetGPD's goes to 1024). Instantiated by
# pipelines/train.py (the lit group's net).
_target_: graspnet2.baselines.networks.PointNetClassifier
config:
  point_mlp: [64, 128, 256]
  head: [128]
  dropout: 0.3
