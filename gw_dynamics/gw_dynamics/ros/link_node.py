"""Link-delay node: runs :class:`gw_dynamics.models.link.module.LinkModule` between the
spacecraft (a streaming module: :class:`gw_dynamics.ros.module_node.StreamModuleNode`).

Inputs: ``/sc_x/plant/truth`` of every spacecraft of the run. Outputs: ``/sc_x/link/beams_in``
(what arrives at both benches of spacecraft x, step by step, published as soon as it can be
computed: ~100 steps ahead of the receiver) and ``/clock``.
"""
from gw_dynamics.models.link.module import LinkModule
from gw_dynamics.ros.executor_node import main_for
from gw_dynamics.ros.module_node import StreamModuleNode


class LinkDelayNode(StreamModuleNode):
    MODULE = LinkModule


main = main_for(LinkDelayNode)
