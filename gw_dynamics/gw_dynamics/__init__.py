"""gw_dynamics: the universe of gw-pointing (truth models) and the runtime every package runs on.

``framework`` (module contract, time, seeds, parameters, registry, constants), ``models``
(plant, sensors, orbits, link: numpy/scipy cores, compiled parts, module adapters), ``ros``
(the rclpy layer), ``bag`` (message codec, MCAP storage, recorder and player), ``runner``
(launcher, supervisor, replay, the middleware-free kernel). docs/architecture.md section 1.
"""
