/**:
  ros__parameters:
    plant:
      noise: true                                      # disturbances and actuator noise on
      initial:
        attitude_error_rad: [2.0e-5, -1.5e-5, 1.0e-5]  # initial attitude error about x_b, y_b, z_b
        rate_b_radps: [0.0, 0.0, 0.0]                  # initial body rate relative to the nominal motion
        alpha_mosa2_rad: 0.0                           # offset from the nominal MOSA2 angle at t = 0
        # the run starts on the nominal attitude and MOSA2 angle of the constellation geometry, turning with it
        tm_offset_m: [1.0e-8, -5.0e-9, 2.0e-9, -3.0e-9, 4.0e-9, 1.0e-9]   # TM1 xyz, TM2 xyz in their housings
        laser_on: [true, true]                         # lasers of bench 1, 2 before the first command
        tm_angle_rad: [1.0e-7, -1.0e-7, 5.0e-8, 0.0, 5.0e-8, -1.0e-7]
