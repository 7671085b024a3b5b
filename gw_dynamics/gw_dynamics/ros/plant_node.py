"""Plant node: runs :class:`gw_dynamics.models.plant.module.PlantModule` (the spacecraft's truth
dynamics; the time master of its spacecraft). Topics: in ``dfacs/cmd``, out ``plant/truth``."""
from gw_dynamics.models.plant.module import PlantModule
from gw_dynamics.ros.executor_node import main_for
from gw_dynamics.ros.module_node import ModuleNode


class PlantNode(ModuleNode):
    MODULE = PlantModule


main = main_for(PlantNode)
