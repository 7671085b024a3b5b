"""gw_dfacs: the drag-free and attitude control system of one spacecraft.

Numeric cores (no middleware): ``control`` (attitude / MOSA2 pointing control laws).
ROS 2 adapter: ``dfacs_node``.
"""
