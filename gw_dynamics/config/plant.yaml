/**:
  ros__parameters:
    plant:
      initial:
        attitude_error_rad: [2.0e-5, -1.5e-5, 1.0e-5]   # initial attitude error about x_b, y_b, z_b
        rate_b_radps: [0.0, 0.0, 0.0]
        alpha_mosa2_rad: 0.0
