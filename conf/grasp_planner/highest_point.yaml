# A sampling-free sanity baseline (graspnet2.baselines.highest_point.HighestPointPlanner): one top-down
# grasp at the highest object in the cloud. Checks the evaluation loop, not a serious planner.
_target_: graspnet2.baselines.highest_point.HighestPointPlanner
_partial_: true   # built in each evaluation worker
name: highest_point
depth_m: 0.025     # fingertips this far below the top
ground_m: 0.005    # points above this height are objects
top_band_m: 0.005
radius_m: 0.03
