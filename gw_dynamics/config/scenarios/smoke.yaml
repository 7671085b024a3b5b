# A short three-spacecraft closed loop for tests and quick checks.
/**:
  ros__parameters:
    scenario:
      name: smoke
      description: the paper's closed loop, 30 s
      spacecraft: [a, b, c]
    sim:
      duration_s: 30.0
    navigation:
      pointing:
        use_aoa: false
