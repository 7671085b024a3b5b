"""Plant node: runs :class:`gw_dynamics.plant_module.PlantModule` (the spacecraft's truth
dynamics; the time master of its spacecraft). Topics: in ``dfacs/cmd``, out ``plant/truth``."""
from ..plant_module import PlantModule
from .lockstep import ModuleNode, main_for


class PlantNode(ModuleNode):
    MODULE = PlantModule


main = main_for(PlantNode)
