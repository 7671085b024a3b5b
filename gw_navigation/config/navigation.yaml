/**:
  ros__parameters:
    navigation:
      alpha_beta:
        alpha: 0.05      # attitude residual gain per step
        beta: 0.0005     # rate residual gain per step
