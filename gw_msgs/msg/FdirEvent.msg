# One on-board fault detection, isolation or recovery of a sensor or thruster (gw_navigation.fdir),
# published by navigation on /sc_X/fdir/events when it happens.
std_msgs/Header header
uint64 step

string unit                   # the unit: star_tracker, mosa_angle, grs, thruster_N (N: 1-12)
string kind                   # detected (it reports itself out), isolated (its samples excluded), recovered
string check                  # what saw it: flagged_invalid, frozen, innovation_mean, innovation_variance, consistent, timeout;
                              # thrusters: force_residual, output_estimate, force_consistent, no_redundancy
string action                 # what navigation does about it: coast, exclude, readmit; thrusters: reallocate, reallocated, none
float64 value                 # the check's statistic: sigmas, variance ratio, repeated samples, seconds; thrusters: the force change along it [N]
