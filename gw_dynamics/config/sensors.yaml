/**:
  ros__parameters:
    sensors:
      star_tracker:
        mean_abs_error_rad: 5.0e-6     # per-axis mean |error| of reference paper Table 2 (e_m);
                                       # sigma = 5.0e-6 * sqrt(pi/2) = 6.27 µrad (Table 1: 15 µrad ~ 2.4 sigma)
        fov_deg: [17.5, 13.5]          # Table 1
        boresight_b: [0.0, 0.0, 1.0]   # on the anti-Sun face: z_b (eq 12 orientation) points ~150 deg from the Sun
        sun_exclusion_deg: 30.0        # typical star tracker Sun exclusion half angle
        body_exclusion_deg: 15.0       # bright planets / Earth-Moon exclusion half angle
        misalignment_rad: [0.0, 0.0, 0.0]  # rotation b -> tracker frame (mounting error); the
                                       # paper neglects slow errors (sec. 2.2)
      grs:                             # readout noise (paper eq 6, Fig. 3): S^1/2 = A sqrt(1 + (f_c/f)^(2 n))
        position_asd_m: [1.8e-9, 1.8e-9, 1.8e-9]     # A, white above f_c: LISA Pathfinder in flight
                                                     # 1.2-2.4 nm/rtHz (Armano et al. 2017, PRD 96, 062004)
        angle_asd_rad: [1.0e-7, 1.0e-7, 1.0e-7]      # A: 100 nrad/rtHz (paper Fig. 3 level; LPF 83-170)
        corner_hz: 1.0e-3              # f_c: "white noise above 1 mHz" (paper sec. 2.2)
        low_slope: 1                   # n: ASD ~ 1/f below f_c, the tail LPF measured (Armano 2017)
        range_m: 1.0e-4                # readout full scale, position channels [m] (assumed): where a saturated channel sits
      mosa_angle:
        asd_rad: 1.0e-7                # MOSA2 angle sensor noise [rad/rtHz] (assumed)
      paam:
        asd_rad: 1.0e-8                # PAAM position readback noise, each axis [rad/rtHz] (assumed;
                                       # 22 nrad per 10 Hz sample, ~1 % of the point-ahead angle)
      ccd:
        fov_half_rad: 1.0e-3           # acquisition sensor field of view, +-1 mrad (assumed)
        noise_rad: 5.0e-7              # 1-sigma per axis per sample
        threshold_w: 1.0e-12
      qpd:
        fov_half_rad: 5.0e-5           # QPD/DWS linear range, +-50 µrad of sky (assumed)
        noise_rad: 1.0e-8              # DWS, 10 nrad per sample
        threshold_w: 1.0e-11
