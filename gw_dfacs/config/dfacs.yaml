/**:
  ros__parameters:
    dfacs:
      pointing_law: hinf         # SC attitude + MOSA2: hinf (config/controller.yaml) or pid
      feedforward: true          # add the torques of the desired trajectory (navigation's reference rate/acceleration)
      damping: 0.7
      bandwidth_hz:              # PID natural frequencies, integral corner a decade below
                                 # (attitude and mosa2 are used only with pointing_law pid)
        attitude: 0.01
        mosa2: 0.02
        dragfree: 0.05
        suspension: 0.01
        tm_attitude: 0.01
      thrusters:
        bias_n: 5.0e-5           # common thrust level (mid-range of 1-100 uN); the layout is balanced
