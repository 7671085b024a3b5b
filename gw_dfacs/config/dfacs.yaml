/**:
  ros__parameters:
    dfacs:
      pd:
        attitude_bandwidth_hz: 0.01
        mosa_bandwidth_hz: 0.02
        damping: 0.7
