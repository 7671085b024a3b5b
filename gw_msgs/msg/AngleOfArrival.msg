# Angle of arrival of the incoming beam on the two optical benches, measured in each MOSA
# frame (paper eq 15): the incoming beam's reversed direction is [1, -lambda, eta] in T_i.
# Published every step by the CCD (wide field, coarse) and by the QPD/DWS (narrow field,
# fine); detected is false when the beam is outside the field of view or below threshold.
std_msgs/Header header
uint64 step

uint8 SENSOR_CCD = 0
uint8 SENSOR_QPD = 1

uint8 sensor
bool[2] detected                # bench 1 / bench 2
float64[2] lambda_rad           # in-plane angle (about z_Ti) [rad]; 0 when not detected
float64[2] eta_rad              # out-of-plane angle (about y_Ti) [rad]; 0 when not detected
float64[2] power_w              # received optical power [W]
