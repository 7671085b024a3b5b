"""DFACS node: runs :class:`gw_dfacs.dfacs_module.DfacsModule`. Topics: in
``navigation/solution``; out ``dfacs/cmd``."""
from gw_dynamics.nodes.lockstep import ModuleNode, main_for

from .dfacs_module import DfacsModule


class DfacsNode(ModuleNode):
    MODULE = DfacsModule


main = main_for(DfacsNode)
