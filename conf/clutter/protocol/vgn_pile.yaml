# VGN/GIGA's pile protocol: 5 objects dropped (walls removed), a round ends after 2 consecutive
# failures, when the planner finds nothing, or when cleared; 100 rounds per seed, seeds 0-4.
#   python evaluate.py clutter/protocol=vgn_pile
_target_: graspnet2.eval.clutter.ClutterProtocol
name: vgn_pile
num_objects: 5
scene: pile
max_attempts: null
max_consecutive_failures: 2
rounds: 100
seeds: [0, 1, 2, 3, 4]
end_on_no_grasps: true
