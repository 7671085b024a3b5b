/**:
  ros__parameters:
    link:
      delay_mode: ephemeris          # ephemeris: light time solved on the orbits; fixed: fixed_delay_s
      fixed_delay_s: 10.0
      max_offset_divergences: 5.0    # a beam pointed further than this many divergence angles does not arrive
