# Pose of one test mass (TM) relative to the centre of its electrode housing, in the
# housing frame (nominally the MOSA frame T_i of its optical bench). Attitude angles are
# small rotations about the housing x, y, z axes (the TM stays within ~um / ~urad).
float64[3] r_h_m          # TM centre of mass relative to the housing centre [m]
float64[3] phi_h_rad      # TM attitude relative to the housing, small angles about x, y, z [rad]
