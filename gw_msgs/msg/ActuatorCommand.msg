# DFACS actuator command for step `step`, applied by the plant over [t_k, t_k+1).
std_msgs/Header header
uint64 step

float64[3] f_tm1_n              # GRS electrostatic force on TM1, housing-1 frame [N]
float64[3] t_tm1_nm             # GRS electrostatic torque on TM1, housing-1 frame [N m]
float64[3] f_tm2_n              # GRS electrostatic force on TM2, housing-2 frame [N]
float64[3] t_tm2_nm             # GRS electrostatic torque on TM2, housing-2 frame [N m]
float64[12] thrust_n            # commanded thrust of each micro-thruster (1-100 uN, 0.1 uN steps) [N]
float64[3] f_thr_b_n            # net force the allocation intends, frame b [N]
float64[3] t_thr_b_nm           # net torque the allocation intends, frame b [N m]
float64 t_mosa2_nm              # MOSA2 drive torque about z_b [N m]
float64[4] paam_rad             # PAAM angles to set [b1 in, b1 out, b2 in, b2 out] [rad]
bool[2] laser_on                # laser on/off per bench
