# Large-angle case (issue 4): the spacecraft starts ~30 deg away from its desired attitude
# (tens of degrees about each axis) and slowly turning. The MEKF is global (multiplicative
# quaternion error, no small-angle assumption) and converges; the small-angle filter of the
# paper's ref. [12], linearised about the desired attitude, does not. DFACS slews back at its
# torque limit (1e-5 N m: ~1e-8 rad/s^2, so the error stays large over the run).
/**:
  ros__parameters:
    scenario:
      name: large_angle
      description: initial attitude error of ~30 deg; MEKF vs the small-angle baseline
      spacecraft: [a, b, c]
    sim:
      duration_s: 600.0
    plant:
      initial:
        attitude_error_rad: [0.35, -0.30, 0.25]
        rate_b_radps: [2.0e-5, -1.0e-5, 1.5e-5]
