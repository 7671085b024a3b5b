# Navigation and guidance output of one spacecraft for step `step`: attitude estimate,
# pointing error fed to DFACS, point-ahead angles and payload commands.
std_msgs/Header header
uint64 step

uint8 ESTIMATOR_MEKF = 0          # multiplicative EKF fused with GRS and MOSA sensors (paper 3.4)
uint8 ESTIMATOR_STAR_TRACKER = 1  # raw star tracker, no filter
uint8 ESTIMATOR_ST_KF = 2         # Kalman filter on the star tracker only
uint8 ESTIMATOR_SMALL_ANGLE = 3   # small-angle pseudo-linear filter (paper ref. [12])
uint8 ESTIMATOR_PASSTHROUGH = 4   # first-order smoothing of the measurements (backbone)

uint8 POINTING_FROM_ATTITUDE = 0  # eqs 12-14 from the desired optical axes and the attitude
uint8 POINTING_FROM_AOA = 1       # eq 18 from CCD/QPD angles of arrival on both benches

uint8 estimator
geometry_msgs/Quaternion q_bi_est     # estimated SC attitude (b relative to i)
float64[3] omega_b_est_radps          # estimated SC rate in b [rad/s]
float64 alpha_mosa2_est_rad           # estimated MOSA2 angle [rad]
float64 omega_mosa2_est_radps         # estimated MOSA2 rate [rad/s]
TestMassState[2] tm_est               # estimated TM poses and rates, housing frames
float64[9] p_att_rad2                 # covariance of the attitude error vector (row-major 3x3) [rad^2]
float64[44] p_diag                    # diagonal of the error-state covariance (units of each state squared;
                                      # gw_navigation.mekf: the paper's 32, then force, torque, GRS drift)
float64[3] f_dist_b_est_n             # estimated unknown force on the platform, frame b [N] (0: not estimated)
float64[3] t_dist_b_est_nm            # estimated unknown torque on the platform, frame b [N m] (0: not estimated)
float64 star_tracker_sigma_rad        # per-axis 1-sigma star tracker noise (angle) the filter weighs its next sample with [rad]:
                                      # the datasheet's, or its on-board estimate (navigation.mekf.star_tracker_noise); 0: no such filter
bool valid                            # false until the estimator is initialised

uint8 pointing_source
geometry_msgs/Quaternion q_bi_ref     # desired SC attitude
float64[3] omega_b_ref_radps          # rate of the desired attitude, frame b [rad/s]
float64[3] att_err_rad                # SC attitude pointing error (theta, phi, psi about x_b, y_b, z_b) [rad]
float64 alpha_mosa2_err_rad           # MOSA2 pointing error [rad]
float64 alpha_mosa2_ref_rad           # desired MOSA2 angle [rad]
float64[3] domega_b_ref_radps2        # angular acceleration of the desired attitude, frame b [rad/s^2] (DFACS feedforward)
float64 omega_mosa2_ref_radps         # rate of the desired MOSA2 angle [rad/s]
float64 domega_mosa2_ref_radps2       # acceleration of the desired MOSA2 angle [rad/s^2] (DFACS feedforward)

float64[2] paa_rad                    # point-ahead angle of bench 1, bench 2 (eq 9) [rad]
float64[2] paa_inplane_rad            # in-plane component (eq 10), signed [rad]
float64[2] paa_outplane_rad           # out-of-plane component (eq 11), signed [rad]
float64[4] paam_cmd_rad               # PAAM command [b1 in, b1 out, b2 in, b2 out] [rad]
bool[2] laser_cmd                     # laser on/off request per bench
bool[12] thruster_isolated            # on-board FDIR: thruster switched off, the allocation re-solved on the others
float64[12] thruster_out_n            # believed thrust of an isolated thruster [N] (one stuck open delivers it anyway)
uint8[2] link_state                   # acquisition state of the link at bench 1 / 2 (AcquisitionStatus.STATE_*)
