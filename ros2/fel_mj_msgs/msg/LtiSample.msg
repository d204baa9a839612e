# One kept sample of one simulation of a paper reproduction (fel-mj reproduce, reproduce.mcap):
# the signals of an LTI FEL loop or of an anti-fluctuator loop. Each array holds one value per
# channel of the loop (m of them); a signal the loop does not have is an empty array.

float64 t            # the sample's simulation time since the start of its run [s] (also the log time)
float64[] r          # the reference r
float64[] target     # what the error compares with: W r with a prefilter, else r (empty in an anti-fluctuator run)
float64[] y          # the plant's output y
float64[] e          # the error e fed back
float64[] u_ff       # the learned feedforward u_ff
float64[] u_fb       # the feedback u_fb, the learning signal
float64 theta_norm   # Frobenius norm of the learned parameters Theta (m x l)
float64[] theta      # Theta row-major, when m l <= 32 (else empty)
float64[] u          # the plant's input (anti-fluctuator runs)
float64[] a          # the anti-fluctuator's output (anti-fluctuator runs)
float64[] d          # the disturbance (anti-fluctuator runs)
bool af_on           # the anti-fluctuator acts (anti-fluctuator runs)
