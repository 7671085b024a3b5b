# Beams arriving at both benches of one spacecraft at header.stamp.
std_msgs/Header header
uint64 step
ArrivingBeam[2] bench           # at bench 1 (pointing to one peer), bench 2 (the other peer)
