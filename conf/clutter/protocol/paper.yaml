# The paper's clutter-removal protocol (VI.B, Table I): 6 objects dropped in a pile, a round ends
# after 10 attempts or when the table is cleared; an empty grasp set costs a failed attempt.
#   python evaluate.py clutter/protocol=paper      (the default; clutter/protocol=vgn_pile, ...)
# A new protocol is one file here (graspnet2.eval.clutter.ClutterProtocol's fields).
_target_: graspnet2.eval.clutter.ClutterProtocol
name: paper   # the round files and result folders record it; resume checks it
num_objects: 6
scene: pile
max_attempts: 10
max_consecutive_failures: null
rounds: 20
seeds: [0]
end_on_no_grasps: false
