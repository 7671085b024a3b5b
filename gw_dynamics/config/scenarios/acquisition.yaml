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
