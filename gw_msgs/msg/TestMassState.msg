# Pose and rate of one test mass (TM) relative to its electrode housing, housing frame.
float64[3] r_h_m          # TM centre of mass relative to the housing centre [m]
float64[3] phi_h_rad      # TM attitude relative to the housing, small angles about x, y, z [rad]
float64[3] v_h_mps        # d/dt r_h_m [m/s]
float64[3] omega_h_radps  # TM angular rate relative to the housing, housing frame [rad/s]
