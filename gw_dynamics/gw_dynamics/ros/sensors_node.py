"""Sensors node: runs :class:`gw_dynamics.models.sensors.module.SensorsModule`. Topics: in
``plant/truth``, ``link/beams_in``; out ``sensors/frame``."""
from gw_dynamics.models.sensors.module import SensorsModule
from gw_dynamics.ros.executor_node import main_for
from gw_dynamics.ros.module_node import ModuleNode


class SensorsNode(ModuleNode):
    MODULE = SensorsModule


main = main_for(SensorsNode)
