# Random cameras looking at the tote centre (paper step 16): 640 x 480, N_cam views per scene.
cameras_per_scene: 5
intrinsics:                    # graspnet2.geometry.camera.CameraIntrinsics (pixels)
  width: 640
  height: 480
  fx: 615.0
  fy: 615.0
  cx: 319.5
  cy: 239.5
pose:                          # graspnet2.scenes.CameraPoseConfig
  target_world: [0.0, 0.0, 0.0]        # o_w, the tote centre on the ground
  distance_range_m: [0.5, 0.8]
  elevation_range_deg: [40.0, 90.0]
  azimuth_range_deg: [0.0, 360.0]
observe:                       # graspnet2.sim.ObserveConfig
  tote_size_m: 0.2             # crop to the 200 x 200 mm tote region
  min_z_m: -0.01
  render:
    backend: embree            # measured fastest here (docs/simulation.md); or tiny / egl (pybullet)
    max_depth_m: 3.0
  noise:
    enabled: false             # optional depth noise model
