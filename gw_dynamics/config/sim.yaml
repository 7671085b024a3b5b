# Run-wide settings every node reads. The simulation step is defined here and nowhere else.
/**:
  ros__parameters:
    sim:
      step_ns: 100000000        # 0.1 s (reference paper Table 1)
      duration_s: 4000.0        # default run length (reference paper Table 1); scenarios override
      seed: 1                   # run seed; every random stream derives from it (gw_dynamics.framework.seeds)
    run:
      watchdog_timeout_s: 10.0  # wall seconds a node may wait for an input before it stops the run
      startup_timeout_s: 120.0  # wall seconds for every node to connect and pass the start gate
      realtime: false           # pace simulated time to wall time (plants)
      record: true              # each node records what it publishes (needs run.dir)
      restart: true             # the supervisor restarts a killed navigation or DFACS process
                                # (distributed layout, recording on); it rebuilds its state
                                # from its last checkpoint and rejoins the lockstep
      restart_window_s: 60.0    # a second kill of the same node within this simulated time
                                # after its restart point stops the run, naming it
      checkpoint_s: 10.0        # flight nodes checkpoint their module every this many
                                # simulated seconds (0: never; a restart rebuilds from step 0)
      restart_generation: 0     # set by the supervisor only: the life of a restarted node
      null_modules: false       # benchmark only: modules publish default records, no numeric work
      intra_process: true       # composed layout: per-step messages between its nodes handed over
                                # in the process (as rclcpp's intra-process comms), on DDS only
                                # for subscribers outside it; false: every message through DDS
