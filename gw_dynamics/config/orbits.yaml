# Constellation orbits (gw_dynamics.models.orbits.core.OrbitConfig): the true heliocentric orbits of
# spacecraft A, B, C, their ephemeris and the light times (the plant, the link delay). The
# flight software navigates with the ground's ephemeris (onboard.orbit in
# gw_navigation/config/onboard.yaml), never with these keys; floats are written as floats.
/**:
  ros__parameters:
    orbit:
      # Scenario epoch t = 0 = 2034-03-21T00:00:00 TDB (erfa.cal2jd(2034, 3, 21) = 2400000.5 +
      # 64042.0). Why: near the March equinox, so the Earth sits at heliocentric ecliptic
      # longitude ~180.0 deg (Sun->Earth along -x) and the geometry is easy to read; within
      # Taiji's planned science phase (launch ~2033, Hu & Wu 2017, Natl Sci Rev 4, 685) and
      # inside the validity range of erfa.plan94 / erfa.epv00 (1900-2050 at full accuracy).
      epoch_tdb_jd: 2464042.5
      arm_m: 3.0e+9             # Taiji arm length 3e6 km (reference paper sec. 1, refs [3-4]); "e+9": PyYAML reads 3.0e9 as a string
      lead_angle_deg: 20.0      # centre ahead of the Earth's true longitude at the epoch (Taiji leads the Earth by ~20 deg, Hu & Wu 2017)
      inclination_deg: 60.0     # constellation plane to the ecliptic: the equal-arm design (Dhurandhar et al. 2005, CQG 22, 481)
      phase_deg: 0.0            # mean anomaly of A at t = 0 (0: A at perihelion, the sunward/ecliptic-south vertex); a free choice
      planets: true             # Sun + eight planets (reference paper sec. 3.2 PAA simulation and Table 1); false = Sun only (Keplerian)
      sample_s: 600.0           # ephemeris sample spacing; quintic Hermite error stays at round-off (~1e-4 m) (gw_dynamics.models.orbits.core docstring)
      # Each spacecraft's initial state offset from the design above, J2000 equatorial: the
      # orbit-determination error (the ground's ephemeris, onboard.orbit, is the design). Zero
      # here; a scenario's dispersions draw it per spacecraft (the acquisition scenario's): a
      # value set here is every spacecraft's, a shift of the whole constellation.
      od_position_m: [0.0, 0.0, 0.0]     # each SC's initial position offset from the design (the orbit-determination error), J2000
      od_velocity_mps: [0.0, 0.0, 0.0]   # each SC's initial velocity offset from the design, J2000
