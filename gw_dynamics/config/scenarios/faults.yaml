# The paper's closed loop with faults injected on purpose into spacecraft A's attitude
# sensors, GRS channels, PAAM, thrusters and incoming laser link, one after the other (gw_dynamics.framework.faults: the truth's
# schedule), and the on-board FDIR (gw_navigation.fdir) finding them from what navigation
# sees. B and C run without faults of their own (B's beam to A is cut once: A sees it):
# nothing may be detected there. 1200 s; summary.json's
# "faults" says when each fault was detected, by which check, and when navigation recovered.
/**:
  ros__parameters:
    scenario:
      name: faults
      description: "the paper's closed loop with star tracker, GRS, MOSA angle, PAAM, thruster and laser link faults seen on A, and the on-board FDIR"
      spacecraft: [a, b, c]
      metrics:
        settle_s: 100.0
        control_settle_s: 200.0
        baselines: false
    sim:
      duration_s: 1200.0
    navigation:
      pointing:
        use_aoa: false
    faults:
      enabled: true
      grs_tm2_dropout:            # TM2's readout channel reports nothing for 20 s
        spacecraft: a
        unit: grs
        test_mass: 2
        kind: dropout
        start_s: 150.0
        duration_s: 20.0
      link_cut:                   # B's beam towards A (its bench 2) cut at the source for 30 s: A1 misses it
        spacecraft: b             # one light time (~10 s) later
        unit: laser_link
        bench: 2
        kind: interrupted
        start_s: 220.0
        duration_s: 30.0
      st_outage:                  # the tracker reports no solution for 30 s
        spacecraft: a
        unit: star_tracker
        kind: outage
        start_s: 300.0
        duration_s: 30.0
      st_frozen:                  # it repeats its last quaternion as valid for 30 s
        spacecraft: a
        unit: star_tracker
        kind: frozen
        start_s: 450.0
        duration_s: 30.0
      st_bias:                    # its solution jumps by 30 urad about x for 60 s
        spacecraft: a
        unit: star_tracker
        kind: bias
        start_s: 600.0
        duration_s: 60.0
        value: [3.0e-5, 0.0, 0.0]
      paam_stuck:                 # bench 1's PAAM jams at its zero for 60 s (its command, the point-ahead
        spacecraft: a             # angles, is ~2 urad in plane and out of plane): A's beam to B mispointed
        unit: paam
        bench: 1
        kind: stuck
        start_s: 700.0
        duration_s: 60.0
        value: [0.0, 0.0]
      st_noise:                   # its noise ten times the datasheet's for 60 s
        spacecraft: a
        unit: star_tracker
        kind: noise
        start_s: 800.0
        duration_s: 60.0
        value: 10.0
      grs_tm1_saturation:         # TM1's position readout sits at its full scale for 10 s
        spacecraft: a
        unit: grs
        test_mass: 1
        kind: saturation
        start_s: 900.0
        duration_s: 10.0
      mosa_dropout:               # the MOSA angle sensor reports invalid for 20 s
        spacecraft: a
        unit: mosa_angle
        kind: dropout
        start_s: 950.0
        duration_s: 20.0
      thr_stuck_on:               # thruster 11 delivers 20 uN whatever it is commanded from 1000 s on
        spacecraft: a
        unit: thruster
        thruster: 11
        kind: stuck_on
        start_s: 1000.0
        value: 2.0e-5
