# Every sensor output of one spacecraft for one step, as the sensor interface unit hands it to
# the navigation computer (one message per step instead of five: docs/architecture.md,
# "Topics"). Each member keeps its own header (stamp = its sample time, t_k here).
std_msgs/Header header
uint64 step
StarTracker star_tracker        # eqs 4-5
GrsReadout grs                  # eq 6, both test masses
MosaAngle mosa_angle            # eq 7
AngleOfArrival ccd              # wide field, coarse (eq 15)
AngleOfArrival qpd              # narrow field, fine: QPD / DWS (eq 15)
PaamReadback paam               # PAAM position readback of both benches
