"""Navigation-and-guidance node: runs :class:`gw_navigation.navigation_module.NavigationModule`.
Topics: in ``sensors/frame``, ``dfacs/cmd`` (previous step); out ``navigation/solution``."""
from gw_dynamics.ros.executor_node import main_for
from gw_dynamics.ros.module_node import ModuleNode

from gw_navigation.navigation_module import NavigationModule


class NavigationNode(ModuleNode):
    MODULE = NavigationModule


main = main_for(NavigationNode)
