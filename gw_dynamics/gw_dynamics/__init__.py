"""gw_dynamics: the physical world of gw-pointing and the shared simulation runtime.

Numeric cores (no middleware): ``simtime``, ``seeds``, ``params``, ``quaternion``,
``msgdefs``, ``codec``, ``bag`` and the plant/sensor/link models. ROS 2 adapters live in
``gw_dynamics.nodes``; the process launcher in ``gw_dynamics.launch``.
"""
