# MOSA2 rotation angle sensor (paper eq 7).
std_msgs/Header header
uint64 step
float64 alpha_mosa2_rad         # measured MOSA2 angle about z_b from nominal [rad]
bool valid
