# Star tracker output (reference paper eqs 4-5): q_bi_meas = q_bi (x) q_noise.
std_msgs/Header header          # stamp = simulated time of the exposure
uint64 step

uint8 STATUS_OK = 0
uint8 STATUS_SUN_EXCLUSION = 1    # the Sun is inside the exclusion cone of the boresight
uint8 STATUS_BODY_EXCLUSION = 2   # a bright body (planet) is inside its exclusion cone
uint8 STATUS_FAULT = 3            # no solution (e.g. rate too high)

geometry_msgs/Quaternion q_bi_meas  # measured SC attitude (b relative to i); identity when not valid
bool valid
uint8 status
float64 sigma_rad                   # 1-sigma per-axis noise of q_bi_meas's error angle [rad]
