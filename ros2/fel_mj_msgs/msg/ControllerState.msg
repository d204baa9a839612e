# What the feedforward learner of a fel_mj run saw and did at one control step.
# Written at the log's view rate; every step of a segment is in fel_mj_msgs/Segment.
# Per-joint arrays are in the order of sensor_msgs/JointState on /joint_states.

uint8 PHASE_WRITE=1    # a scored trial (the arm writes the task)
uint8 PHASE_RETURN=2   # the unscored path back to the start

std_msgs/Header header    # stamp: the step's time
uint32 trial              # trial number, counted from 1; a return path carries the trial it follows
uint8 phase               # PHASE_WRITE or PHASE_RETURN
float64[] e               # the error fed back per joint, target minus measured angle [rad]
float64[] u_ff            # the learned feedforward torque per joint [N m]
float64[] u_fb            # the feedback torque per joint, the learning signal [N m]
float64 pen_error         # distance of the pen from the intended pen position [m]
float64 param_norm        # Frobenius norm of the learned parameters
