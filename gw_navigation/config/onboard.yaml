# On-board knowledge: what the flight software (navigation and DFACS) believes about its
# spacecraft, its sensors and the constellation. It is NOT the truth: the universe the plant,
# sensors and link delay simulate is gw_dynamics/config (spacecraft.yaml, sensors.yaml,
# orbits.yaml, ...), which the flight software never reads (each node is given its own
# world's files only: gw_dynamics.runner.spec.world_files). Here: the design (nominal) values
# of the on-board database, the ground's orbit ephemeris and the noise the filters assume.
# In the `paper` scenario the truth is nominal too, so both agree (a test keeps them equal);
# `paper_dispersed` draws the truth around them (gw_dynamics.framework.dispersions).
/**:
  ros__parameters:
    onboard:
      spacecraft:                                    # mass properties and actuators (design values)
        mass_kg: 700.0
        inertia_diag_kgm2: [450.0, 450.0, 450.0]
        inertia_products_kgm2: [0.0, 0.0, 0.0]       # Ixy, Ixz, Iyz: principal axes along b by design
        com_offset_b_m: [0.0, 0.0, 0.0]              # the CoM where the design puts it (frame b origin)
        mosa2:
          mass_kg: 20.0
          inertia_diag_kgm2: [0.3, 0.8, 0.8]
          pivot_b_m: [0.0433, -0.025, 0.0]
          com_from_pivot_t2_m: [0.3, 0.0, 0.0]
          torque_max_nm: 1.0e-3
          torque_noise_asd_nm: 1.0e-9
        tm:
          mass_kg: 1.96
          inertia_kgm2: 6.9e-4
          stiffness_position_s2: [-1.0e-6, -1.0e-6, -1.0e-6]
          stiffness_angle_s2: [-1.0e-6, -1.0e-6, -1.0e-6]
        grs:
          housing1_t1_m: [0.35, 0.0, 0.0]
          housing2_from_pivot_t2_m: [0.30, 0.0, 0.0]
          force_noise_asd_n: 1.0e-14
          torque_noise_asd_nm: 2.3e-16
          force_max_n: 1.0e-6
          torque_max_nm: 1.0e-9
        thrusters:
          positions_b_m: [0.7071, 0.7071, 0.3, 0.7071, 0.7071, 0.3, 0.7071, 0.7071, 0.3,
                          -0.7071, 0.7071, -0.3, -0.7071, 0.7071, -0.3, -0.7071, 0.7071, -0.3,
                          -0.7071, -0.7071, 0.3, -0.7071, -0.7071, 0.3, -0.7071, -0.7071, 0.3,
                          0.7071, -0.7071, -0.3, 0.7071, -0.7071, -0.3, 0.7071, -0.7071, -0.3]
          directions_b: [-0.9939, -0.1104, 0.0, -0.1104, -0.9939, 0.0, -0.2032, -0.2032, -0.9578,
                         0.1104, -0.9939, 0.0, 0.9939, -0.1104, 0.0, 0.2032, -0.2032, 0.9578,
                         0.9939, 0.1104, 0.0, 0.1104, 0.9939, 0.0, 0.2032, 0.2032, -0.9578,
                         -0.1104, 0.9939, 0.0, -0.9939, 0.1104, 0.0, -0.2032, 0.2032, 0.9578]
          min_n: 1.0e-6
          max_n: 1.0e-4
          resolution_n: 1.0e-7
          misalignment_rad: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                             0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                             0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
          gain: [1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0]
          noise_asd_n: 1.0e-7
        srp:                                         # the on-board solar pressure model
          area_m2: 3.0
          reflectivity: 0.3
          cop_offset_b_m: [0.01, -0.01, 0.02]
          intensity_noise_asd_rel: 1.0e-3
      payload:
        laser_power_w: 2.0
        wavelength_m: 1.064e-6
        telescope_diameter_m: 0.4
        beam_waist_m: 0.17
        paam_range_rad: 5.0e-5
      sensors:                                       # the noise the estimators assume (datasheets)
        star_tracker:
          mean_abs_error_rad: 5.0e-6                 # per axis; sigma = 5.0e-6 * sqrt(pi/2)
        grs:                                         # white levels and the 1/f tail below corner_hz
          position_asd_m: [1.8e-9, 1.8e-9, 1.8e-9]
          angle_asd_rad: [1.0e-7, 1.0e-7, 1.0e-7]
          corner_hz: 1.0e-3
          low_slope: 1
          range_m: 1.0e-4                            # readout full scale, position [m] (a readout there is saturated)
        mosa_angle:
          asd_rad: 1.0e-7
        paam:
          asd_rad: 1.0e-8                            # PAAM position readback (the mechanism's datasheet)
      orbit:                                         # the ground's ephemeris of the constellation
        epoch_tdb_jd: 2464042.5
        arm_m: 3.0e+9
        lead_angle_deg: 20.0
        inclination_deg: 60.0
        phase_deg: 0.0
        planets: true
        sample_s: 600.0
