# One on-board fault detection, isolation or recovery of a sensor (gw_navigation.fdir),
# published by navigation on /sc_X/fdir/events when it happens.
std_msgs/Header header
uint64 step

string unit                   # the sensor: star_tracker, mosa_angle, grs
string kind                   # detected (it reports itself out), isolated (its samples excluded), recovered
string check                  # what saw it: flagged_invalid, frozen, innovation_mean, innovation_variance, consistent, timeout
string action                 # what navigation does about it: coast, exclude, readmit
float64 value                 # the check's statistic: sigmas, variance ratio, repeated samples, seconds
