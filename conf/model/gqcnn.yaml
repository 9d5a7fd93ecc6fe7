# GQ-CNN (Dex-Net 2.0), CPU-sized (graspnet2.baselines.networks.GQCNN): convs 16-16-pool-32-32-pool,
# fc 128, gripper-depth branch 16, merged fc 64 -> 1 (Dex-Net: 64 channels, 1024-unit layers).
_target_: graspnet2.baselines.networks.GQCNN
config:
  crop_px: ${data.config.depth_features.crop_px}
  conv: [16, 16, 32, 32]
  fc: 128
  pose: 16
  merge: 64
  dropout: 0.3
