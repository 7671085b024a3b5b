# One on-board fault detection, isolation or recovery of a sensor or thruster (gw_navigation.fdir),
# published by navigation on /sc_X/fdir/events when it happens.
std_msgs/Header header
uint64 step

string unit                   # the unit: star_tracker, mosa_angle, grs, thrusters
string kind                   # detected (it reports itself out), isolated (its samples excluded), recovered
string check                  # what saw it: flagged_invalid, frozen, innovation_mean, innovation_variance, consistent, timeout;
                              # thrusters: force_residual, force_consistent
string action                 # what navigation does about it: coast, exclude, readmit, none (thrusters: detected only)
float64 value                 # the check's statistic: sigmas, variance ratio, repeated samples, seconds; thrusters: the residual force's change [N]
