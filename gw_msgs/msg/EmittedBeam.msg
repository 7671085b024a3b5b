# The beam one optical bench emits at the stamp of the SpacecraftTruth that carries it.
float64[3] r_i_m                # bench (telescope pupil) position, frame i [m]
float64[3] v_i_mps              # bench velocity, frame i [m/s]
float64[3] k_i                  # unit emission direction after the PAAM, frame i
float64 power_w                 # emitted power [W]
uint8 sc                        # emitting spacecraft: 0 = A, 1 = B, 2 = C
uint8 bench                     # emitting bench (MOSA): 1 or 2
bool laser_on
