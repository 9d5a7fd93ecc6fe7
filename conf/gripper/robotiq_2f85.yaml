# Robotiq 2F-85: 85 mm stroke, 22 mm wide pads, ~55 mm fingers from the palm. Metres.
name: robotiq_2f85
max_opening_m: 0.085
finger_length_m: 0.055
finger_width_m: 0.022
finger_thickness_m: 0.012
palm_thickness_m: 0.050
palm_width_m: 0.070
palm_length_m: 0.140
max_grip_force_n: 235.0
