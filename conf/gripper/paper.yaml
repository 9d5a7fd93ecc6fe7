# The paper's low-cost parallel-jaw gripper (VI.B): 60 mm opening. Finger sizes are not given
# in the paper; these keep d_max = 40 mm (eq. 4) inside the finger length. Metres.
name: paper_lowcost_60mm
max_opening_m: 0.060
finger_length_m: 0.045
finger_width_m: 0.020
finger_thickness_m: 0.008
palm_thickness_m: 0.020
palm_width_m: 0.030
palm_length_m: null
max_grip_force_n: 40.0
