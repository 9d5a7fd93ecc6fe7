# Franka Emika Panda hand: 80 mm stroke, ~54 mm fingers, 200 mm wide hand body. Metres.
name: franka_panda
max_opening_m: 0.080
finger_length_m: 0.054
finger_width_m: 0.020
finger_thickness_m: 0.010
palm_thickness_m: 0.060
palm_width_m: 0.060
palm_length_m: 0.200
max_grip_force_n: 70.0
