/**:
  ros__parameters:
    navigation:
      alpha_beta:
        alpha: 0.2       # residual gain per step (critically damped alpha-beta: beta = alpha^2/(2-alpha))
        beta: 0.02       # rate residual gain per step
