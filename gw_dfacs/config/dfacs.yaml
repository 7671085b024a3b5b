/**:
  ros__parameters:
    dfacs:
      damping: 0.7
      bandwidth_hz:              # loop natural frequencies (PID, integral corner a decade below)
        attitude: 0.01
        mosa2: 0.02
        dragfree: 0.05
        suspension: 0.01
        tm_attitude: 0.01
      thrusters:
        bias_n: 5.0e-5           # common thrust level (mid-range of 1-100 uN); the layout is balanced
