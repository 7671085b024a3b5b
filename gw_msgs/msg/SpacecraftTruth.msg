# Truth state of one spacecraft (SC) at header.stamp, published by the plant once per step,
# with the beams its two benches emit at that instant (carried by the link-delay node).
# It opens step k of the spacecraft's chain: plant -> sensors -> navigation -> DFACS -> plant.
#
# Conventions (docs/architecture.md): quaternions are Hamilton, scalar w; q_xy is the
# orientation of frame x relative to frame y and maps x-coordinates to y-coordinates
# (v_y = q_xy * v_x * q_xy^-1). Frames: i = J2000 heliocentric inertial (ICRS axes),
# b = SC body (x on the bisector of the two MOSA optical axes, z normal to their plane),
# T1/T2 = MOSA frames (x = optical axis, z parallel to z_b).
std_msgs/Header header          # stamp = simulated time t_k; frame_id = "J2000"
uint64 step                     # step index k (t_k = k * step_ns)

float64[3] r_i_m                # SC centre of mass, heliocentric, frame i [m]
float64[3] v_i_mps              # SC centre-of-mass velocity, frame i [m/s]
geometry_msgs/Quaternion q_bi   # SC attitude (b relative to i)
float64[3] omega_b_radps        # SC angular rate relative to i, in b [rad/s]
float64 alpha_mosa2_rad         # MOSA2 rotation about z_b from its nominal position [rad]
float64 omega_mosa2_radps       # d/dt alpha_mosa2_rad [rad/s]
TestMassState[2] tm             # TM1 (in MOSA1's housing), TM2 (in MOSA2's housing)

float64[3] f_srp_b_n            # solar radiation pressure force on the SC during this step, frame b [N]
float64[3] t_srp_b_nm           # solar radiation pressure torque about the SC CoM, frame b [N m]
float64[3] f_thr_b_n            # thruster force actually delivered (noise, quantisation), frame b [N]
float64[3] t_thr_b_nm           # thruster torque actually delivered, frame b [N m]
float64[4] paam_rad             # PAAM angles actually set: [bench1 in-plane, bench1 out-of-plane, bench2 in-plane, bench2 out-of-plane] [rad]
bool[2] laser_on                # laser of bench 1 / bench 2 emitting
EmittedBeam[2] bench_out        # what bench 1 / bench 2 emit at header.stamp
