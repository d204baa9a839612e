# Every signal of one segment of a fel_mj run at the full control rate, in one message:
# a scored trial, the unscored return path after it, or a baseline's one trial.
# Per-joint signals are flattened row-major: element k * n_joints + j is step k, joint j.

uint8 PHASE_WRITE=1    # a scored trial (the arm writes the task)
uint8 PHASE_RETURN=2   # the unscored path back to the start

std_msgs/Header header    # stamp: the segment's last step; frame_id: the frame of pen and pen_ref
string controller         # the learner, or the baseline ("pd", "oracle")
uint32 trial              # trial number, counted from 1; a return path carries the trial it follows
uint8 phase               # PHASE_WRITE or PHASE_RETURN
uint32 n_steps            # control steps in the segment
string[] joint_names      # the joints, in the order of every per-joint signal
string[] metric_names     # the trial's metrics (a scored trial only), e.g. pen_error_rms_mm
float64[] metric_values   # their values, in the units their names say
float64[] t               # simulation time of each step since the run's start [s]
float64[] q               # measured joint angles [rad]
float64[] qd              # measured joint velocities [rad/s]
float64[] q_ref           # reference joint angles [rad]
float64[] qd_ref          # reference joint velocities [rad/s]
float64[] tau             # applied joint torques, after the motor limits [N m]
float64[] tau_ff          # feedforward torques, the learner's u_ff [N m]
float64[] tau_fb          # feedback torques, u_fb: the learning signal [N m]
float64[] pen             # pen position x, y in frame_id [m]
float64[] pen_ref         # intended pen position x, y in frame_id [m]
float64[] e               # the error fed back, target minus measured angle [rad]
float64[] param_norm      # Frobenius norm of the learned parameters at each step
