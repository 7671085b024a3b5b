"""Sensors node: runs :class:`gw_dynamics.sensors_module.SensorsModule`. Topics: in
``plant/truth``, ``link/beams_in``; out ``sensors/frame``."""
from ..sensors_module import SensorsModule
from .lockstep import ModuleNode, main_for


class SensorsNode(ModuleNode):
    MODULE = SensorsModule


main = main_for(SensorsNode)
