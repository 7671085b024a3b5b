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
        reinit_after_rejections: 30  # this many star tracker samples in a row beyond the gate: re-initialise the attitude from it (also st_kf)
        kinematic_noise:           # the paper's eta_q (eq 29): white noise on the kinematic rows [unit/sqrt(s)]
          tm_position_m: 0.0
          tm_angle_rad: 0.0
          attitude_rad: 1.0e-9
          mosa2_rad: 0.0
        disturbance:               # what the on-board model misses (mass properties, SRP, thrusters):
          force_rw_n: 1.0e-10      # the unknown force and torque on the platform, random walks
          torque_rw_nm: 1.0e-10    # [N/sqrt(s)], [N m/sqrt(s)] (st_kf: the torque too)
        initial_sigma:
          attitude_rad: 3.0e-5     # about 5 star tracker sigmas
          rate_radps: 1.0e-6
          tm_velocity_mps: 1.0e-8
          force_n: 5.0e-6          # unknown force and torque at the start (thruster gains, SRP)
          torque_nm: 5.0e-6
          grs_drift_rad: 1.0e-9    # the GRS angle readout's drift at the start
        accommodation:             # after the FDIR removed a thruster fault's wrench (Mekf.accommodate)
          tm_velocity: 1.0e-5      # the test masses' relative rates uncertain by this [m/s, rad/s]
        star_tracker_noise:        # an on-board estimate of the star tracker's noise from its innovations
          prior_samples: 0         # the datasheet's variance counts as this many per-axis samples; 0: the datasheet's throughout
      fdir:                        # on-board FDIR of the attitude sensors (gw_navigation.fdir)
        enabled: true
        star_tracker:              # tests on the innovation against the predicted attitude
          window: 100              # samples per test (10 s)
          mean_sigma: 8.0          # |mean| beyond this many datasheet sigma / sqrt(window) on an axis: isolated (a bias)
          var_ratio: 9.0           # mean square beyond this many datasheet sigma^2: isolated (noise >= 3x the datasheet's)
          frozen_after: 3          # this many bit-identical samples in a row: isolated (frozen)
          arm_after_s: 200.0       # the innovation tests start this long after the start (the estimate converges) ...
          rearm_s: 60.0            # ... and this long after a readmission
          max_isolation_s: 600.0   # an inconsistent tracker is readmitted after this anyway
        thrusters:                 # command/response check: TM1's readout against the commanded wrench
          window: 100              # GRS samples per fit of the relative acceleration (10 s)
          threshold_n: 3.0e-6      # a change of the residual force beyond this ...
          persist: 20              # ... for this many samples in a row (2 s) is a thruster fault, ...
          match: 0.1               # ... isolated on the thruster whose signature it lies along (|off-axis| / |change|)
          ref_tau_s: 300.0         # the nominal residual (solar pressure, model errors): its running mean over this
          arm_after_s: 200.0       # the check starts this long after the start
          hold_s: 30.0             # recovered: the residual within half the threshold this long
          max_actions: 4           # isolations and output corrections per fault at most
        paam:                      # command/response check of each bench's PAAM: its readback against its command
          n_sigma: 6.0             # off by more than this many readback sigma on an axis ...
          persist: 3               # ... this many samples in a row (0.3 s): stuck, isolated
          hold: 10                 # recovered: following its command again this many samples (1 s)
        links:                     # each bench's incoming beam (its QPD)
          arm_after_s: 200.0       # nothing judged before (the start's pointing transient)
          arm_s: 10.0              # a link counts as established once seen this long ...
          lost_s: 1.0              # ... and as lost once not seen this long
          hold_s: 2.0              # recovered: seen again this long (with acquisition: and tracking)
      tracker:                     # alpha-beta trackers of the baselines (TM poses, MOSA2 angle)
        alpha: 0.2                 # critically damped: beta = alpha^2 / (2 - alpha)
        beta: 0.022
      star_tracker:
        rate_filter_s: 20.0        # first-order low-pass of the differentiated star tracker rate
      acquisition:                 # laser link acquisition (section 3.1, gw_navigation.acquisition)
        enabled: false             # the acquisition scenario turns it on
        sequence: [A-B, B-C, C-A]  # arms in order; the first spacecraft of an arm transmits (scans)
        cone_rad: 1.0e-5           # uncertainty cone half-angle covered by the spiral
        pitch_divergences: 1.0     # spiral pitch = this x the beam divergence half-angle (no gaps > divergence)
        dwell_divergences: 1.0     # the spiral advances one divergence every dwell_s ...
        dwell_s: 10.0              # ... so a point of the cone stays lit for ~2 x 10 s, the round trip
        max_turn_radps: 0.02       # the spiral turns about its centre at most this fast (speed / r would
                                   # be 0.2 rad/s at 1 µrad): the SC follows it within its pointing
                                   # loops' bandwidth and the other bench's link holds; 0.02 = the
                                   # outer turn's rate, a constant-rate spiral over the 10 µrad cone
        ground_nav_attitude_rad: 1.0e-6   # 1-sigma pointing knowledge error at pre-pointing
                                          # (the orbit-determination error is the truth's:
                                          # orbit.od_* drawn by the scenario's dispersions)
        settle_rad: 2.0e-6         # pre-pointing done when the attitude error stays below this ...
        settle_s: 20.0             # ... for this long
        answer_rad: 1.0e-6         # the receiver turns its laser on when it points this close to the beam it saw
        align_rad: 3.0e-7          # CCD alignment done when the CCD error stays below this ...
        align_s: 15.0              # ... for this long
        qpd_wait_s: 25.0           # after alignment, wait this long for the QPD (> the round trip)
        rough_period_s: 50.0       # laser on/off period in rough correction
        fine_rad: 1.0e-7           # tracking when the QPD error stays below this (99.5 % of the far-field peak) ...
        fine_s: 20.0               # ... for this long
        shaping_radps: 0.05        # desired offsets shaped by a critically damped 2nd-order filter
                                   # (time constant 20 s): smooth slews, with the DFACS feedforward
                                   # the SC and MOSA2 follow them together (established links kept)
        stare_timeout_s: 3000.0    # a receiver gives up staring after this
        max_attempts: 3            # tries per link end
        cone_growth: 1.5           # a retry scans a cone this much wider
