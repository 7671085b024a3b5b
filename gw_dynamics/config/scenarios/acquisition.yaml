# Laser link acquisition of the three arms in sequence (reference paper section 3.1):
# pre-pointing from ground navigation, spiral scan, CCD, rough and fine correction, tracking.
/**:
  ros__parameters:
    scenario:
      name: acquisition
      description: three-arm laser link acquisition (A-B, B-C, C-A), links kept while the next is acquired
      spacecraft: [a, b, c]
      metrics:
        baselines: false         # the estimator comparison belongs to the paper scenario
    sim:
      duration_s: 3000.0
    plant:
      initial:
        laser_on: [false, false]
    navigation:
      pointing:
        use_aoa: true
      acquisition:
        enabled: true
    # the truth's orbits depart from the ground's ephemeris by the orbit-determination error,
    # drawn per spacecraft from the run seed (the flight software is not told): the spiral
    # scan exists to cover it (gw_dynamics.framework.dispersions, orbit.od_*)
    dispersions:
      enabled: true
      groups: [all]
      od_position:
        param: orbit.od_position_m
        group: orbit_determination
        sigma: 3400.0
        source: "LISA Pre-Phase A Report (1998), Table 6.2: 5.94 km rms position after 16 days of radio tracking only, i.e. 3.4 km per axis"
      od_velocity:
        param: orbit.od_velocity_mps
        group: orbit_determination
        sigma: 1.0e-3
        source: "assumed: 1 mm/s per axis (3 m of drift over the 3000 s run: negligible beside the position error)"
