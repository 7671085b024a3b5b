# The reference paper's closed loop (as `paper`) with the truth dispersed: each spacecraft's
# mass properties, solar pressure, thrusters, test-mass coupling, initial state and sensor
# noise drawn from the run seed (gw_dynamics.framework.dispersions) around the nominal values the
# flight software knows (gw_navigation/config/onboard.yaml). The flight software is not told
# (the table is truth: navigation and DFACS never see it). 1-sigma values and their sources:
# README, "Models, parameters and their sources".
/**:
  ros__parameters:
    scenario:
      name: paper_dispersed
      description: the paper's closed loop with dispersed truth (mass properties, SRP, thrusters, TM stiffness, initial state, sensor noise)
      spacecraft: [a, b, c]
      compare_loops: [star_tracker]
      metrics:
        settle_s: 100.0
        control_settle_s: 1500.0
    sim:
      duration_s: 4000.0
    navigation:
      pointing:
        use_aoa: false
    dispersions:
      enabled: true
      groups: [all]
      # ---- mass properties
      mass:
        param: spacecraft.mass_kg
        group: mass_properties
        sigma: 0.01
        relative: true
        source: "assumed: 1 % (7 kg) of the 700 kg platform (Table 1)"
      inertia:
        param: spacecraft.inertia_diag_kgm2
        group: mass_properties
        sigma: 0.03
        relative: true
        source: "assumed: 3 % of each principal moment (pre-launch measurement, propellant)"
      inertia_products:
        param: spacecraft.inertia_products_kgm2
        group: mass_properties
        sigma: 2.0
        source: "assumed: 2 kg m^2 (about 0.5 % of the 450 kg m^2 moments)"
      com_offset:
        param: spacecraft.com_offset_b_m
        group: mass_properties
        sigma: 0.002
        source: "assumed: 2 mm per axis, the platform CoM before in-orbit calibration (TianQin-1 calibrated its SC-TM CoM offset to < 0.1 mm in orbit: Luo et al. 2020, arXiv:2008.09534)"
      # ---- solar radiation pressure
      srp_area:
        param: spacecraft.srp.area_m2
        group: solar_pressure
        sigma: 0.05
        relative: true
        source: "assumed: 5 % of the sunlit area"
      srp_reflectivity:
        param: spacecraft.srp.reflectivity
        group: solar_pressure
        sigma: 0.05
        source: "assumed: 0.05 on the reflectivity 0.3 (optical properties, ageing)"
      srp_cop:
        param: spacecraft.srp.cop_offset_b_m
        group: solar_pressure
        sigma: 0.01
        source: "assumed: 1 cm per axis on the centre of pressure"
      # ---- thrusters
      thruster_misalignment:
        param: spacecraft.thrusters.misalignment_rad
        group: thrusters
        sigma: 1.0e-3
        source: "assumed: 1 mrad per axis of each thruster's mounting (0.06 deg)"
      thruster_gain:
        param: spacecraft.thrusters.gain
        group: thrusters
        sigma: 0.01
        relative: true
        source: "assumed: 1 % scale factor per thruster (calibrated micro-newton thrusters)"
      # ---- test-mass coupling
      tm_stiffness_position:
        param: spacecraft.tm.stiffness_position_s2
        group: test_mass
        sigma: 0.3
        relative: true
        source: "assumed: 30 % per axis (LISA Pathfinder measured about -1.3e-6 s^-2 against the ~-1e-6 s^-2 design class: Armano et al. 2016, PRL 116, 231101)"
      tm_stiffness_angle:
        param: spacecraft.tm.stiffness_angle_s2
        group: test_mass
        sigma: 0.3
        relative: true
        source: "assumed: 30 % per axis, as the translational stiffness"
      # ---- initial state (hand-over to science pointing)
      initial_attitude:
        param: plant.initial.attitude_error_rad
        group: initial_state
        sigma: 2.0e-5
        source: "assumed: 20 µrad per axis after coarse pointing (the nominal error is of that size)"
      initial_rate:
        param: plant.initial.rate_b_radps
        group: initial_state
        sigma: 2.0e-8
        source: "assumed: 20 nrad/s per axis"
      # ---- sensor noise levels (the filters assume the datasheet values)
      star_tracker_noise:
        param: sensors.star_tracker.mean_abs_error_rad
        group: sensor_noise
        sigma: 0.1
        relative: true
        source: "assumed: 10 % unit-to-unit spread of the star tracker accuracy"
      grs_position_noise:
        param: sensors.grs.position_asd_m
        group: sensor_noise
        sigma: 0.2
        relative: true
        source: "LISA Pathfinder in flight: 1.2-2.4 nm/rtHz across channels (Armano et al. 2017, PRD 96, 062004): 20 % about 1.8 nm/rtHz"
      grs_angle_noise:
        param: sensors.grs.angle_asd_rad
        group: sensor_noise
        sigma: 0.2
        relative: true
        source: "LISA Pathfinder in flight: 83-170 nrad/rtHz across channels (Armano et al. 2017): 20 % about 100 nrad/rtHz"
      mosa_angle_noise:
        param: sensors.mosa_angle.asd_rad
        group: sensor_noise
        sigma: 0.2
        relative: true
        source: "assumed: 20 %"
      # ---- star tracker mounting (optional: 0 by default; the paper neglects slow errors)
      star_tracker_misalignment:
        param: sensors.star_tracker.misalignment_rad
        group: star_tracker_alignment
        sigma: 0.0
        source: "0: the paper neglects slow star tracker errors (sec. 2.2); set e.g. 5.0e-6 to study them"
