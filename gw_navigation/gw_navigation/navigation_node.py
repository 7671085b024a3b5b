"""Navigation-and-guidance node: runs :class:`gw_navigation.navigation_module.NavigationModule`.
Topics: in ``sensors/frame``, ``dfacs/cmd`` (previous step); out ``navigation/solution``."""
from gw_dynamics.nodes.lockstep import ModuleNode, main_for

from .navigation_module import NavigationModule


class NavigationNode(ModuleNode):
    MODULE = NavigationModule


main = main_for(NavigationNode)
