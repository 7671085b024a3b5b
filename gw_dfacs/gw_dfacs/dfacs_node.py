"""DFACS node: runs :class:`gw_dfacs.dfacs_module.DfacsModule`. Topics: in
``navigation/solution``; out ``dfacs/cmd``."""
from gw_dynamics.ros.executor_node import main_for
from gw_dynamics.ros.module_node import ModuleNode

from gw_dfacs.dfacs_module import DfacsModule


class DfacsNode(ModuleNode):
    MODULE = DfacsModule


main = main_for(DfacsNode)
