# One on-board fault detection, isolation or recovery of a sensor or thruster (gw_navigation.fdir),
# published by navigation on /sc_X/fdir/events when it happens.
std_msgs/Header header
uint64 step

string unit                   # the unit: star_tracker, mosa_angle, grs_tmN (N: 1-2), thruster_N (N: 1-12), thrusters (a thruster fault no thruster explains), laser_link_N, paam_N (N: the bench)
string kind                   # detected (it reports itself out, or seen but not pinned), isolated (its samples excluded; a thruster switched off), recovered
string check                  # what saw it: flagged_invalid, frozen, innovation_mean, innovation_variance, consistent, timeout;
                              # at_range_limit, in_range (GRS); beam_lost, beam_seen (links); command_response, command_followed (PAAM);
                              # thrusters: force_signature, output_estimate, unexplained, no_redundancy, force_consistent
string action                 # what navigation does about it: coast, exclude, readmit; thrusters: reallocate (DFACS), reallocated, none;
                              # links: attitude_pointing, reacquire; PAAM: none (nothing on board takes its job: reported)
float64 value                 # the check's statistic: sigmas, variance ratio, repeated samples, seconds; thrusters: the thrust change along it [N] (unexplained: the residual force's change [N]); PAAM: readback off its command [sigma]
