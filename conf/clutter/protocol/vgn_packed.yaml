# VGN/GIGA's packed protocol: 5 objects placed upright (random yaw, no overlap), the round ends
# as in vgn_pile; 100 rounds per seed, seeds 0-4.
#   python evaluate.py clutter/protocol=vgn_packed
_target_: graspnet2.eval.clutter.ClutterProtocol
name: vgn_packed
num_objects: 5
scene: packed
max_attempts: null
max_consecutive_failures: 2
rounds: 100
seeds: [0, 1, 2, 3, 4]
end_on_no_grasps: true
