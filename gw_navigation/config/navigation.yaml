/**:
  ros__parameters:
    navigation:
      estimator: mekf              # mekf | st_kf | small_angle | star_tracker (see gw_navigation.estimators)
      guidance:
        anchor_s: 10.0             # desired axes and PAA evaluated every anchor_s, interpolated between
      pointing:
        use_aoa: true              # pointing error from CCD/QPD angles of arrival when the beams are seen (eqs 15-18)
        compensate_paa: true       # PAAM command = the point-ahead angles (eqs 9-11)
      mekf:
        gate_chi2: 100.0           # reject a sensor sample whose normalised innovation^2 per dof exceeds this
        kinematic_noise: 0.0       # extra noise on the kinematic rows of eq 29 (the paper's eta_q); 0: none
        initial_sigma:
          attitude_rad: 3.0e-5     # about 5 star tracker sigmas
          rate_radps: 1.0e-6
          tm_velocity_mps: 1.0e-8
      tracker:                     # alpha-beta trackers of the baselines (TM poses, MOSA2 angle)
        alpha: 0.2                 # critically damped: beta = alpha^2 / (2 - alpha)
        beta: 0.022
      star_tracker:
        rate_filter_s: 20.0        # first-order low-pass of the differentiated star tracker rate
