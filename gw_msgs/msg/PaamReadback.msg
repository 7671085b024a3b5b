# Point-ahead angle mechanism (PAAM) position readback of both benches: the angles the
# mechanisms actually sit at, from their own position sensors (white noise; a command/response
# check on board compares them with the command: gw_navigation.fdir.PaamMonitor).
std_msgs/Header header
uint64 step
float64[4] paam_meas_rad        # measured PAAM angles [b1 in, b1 out, b2 in, b2 out] [rad]
bool valid
