"""gw_dfacs: the drag-free and attitude control system of one spacecraft.

Numeric cores (no middleware): ``controllers`` (attitude / MOSA2 pointing and test-mass
laws), ``hinf`` (the H-infinity controllers in state space, ``hinf_jit`` compiled),
``allocation`` (thruster allocation). Module: ``dfacs_module``; ROS 2 adapter: ``dfacs_node``.
Ground design: ``design.synthesis`` (scripts/synthesize_hinf.sh writes config/controller.yaml).
"""
