"""Link-delay node: runs :class:`gw_dynamics.models.link.module.LinkModule` between the spacecraft.

Inputs: ``/sc_x/plant/truth`` of every spacecraft of the run. Outputs: ``/sc_x/link/beams_in``
(what arrives at both benches of spacecraft x, step by step, published as soon as it can be
computed: ~100 steps ahead of the receiver) and ``/clock``.
"""
from __future__ import annotations

import traceback

from gw_dynamics.models.link.module import LinkModule
from gw_dynamics.framework.params import ConfigError
from gw_dynamics.framework.constants import SPACECRAFT
from gw_dynamics.ros.executor import main_for
from gw_dynamics.ros.step_node import NodeFault, StepNode


class LinkDelayNode(StepNode):
    ROLE = 'link_delay'

    def __init__(self, *, cli_args=None):
        super().__init__('link_delay', cli_args=cli_args)
        try:
            self.module = LinkModule(self.params, None, self.ctx)
        except (ConfigError, ValueError) as exc:
            raise NodeFault(self.fqn, f'bad parameters: {exc}') from None
        self.inp = {}
        for s in self.module.scs:
            port = LinkModule.INPUTS[s]
            self.inp[s] = self.add_input(port.topic, port.type, name=port.name,
                                         callback=self._make_cb(s))
        self.outs = {}
        for port in LinkModule.OUTPUTS:
            if port.name == 'clock' or int(SPACECRAFT.index(port.name[-1])) in self.module.scs:
                self.outs[port.name] = self.add_output(port.topic, port.type, frame_id=port.frame_id,
                                                       required=port.name != 'clock')

    def _make_cb(self, s):
        def cb(k, rec):
            try:
                ok = self.module.add_emission(s, k, rec)
            except Exception as exc:  # noqa: BLE001 - a failing core stops the run, named
                self._internal_error(exc, k)
            for line in self.module.log:
                self.get_logger().error(line)
            self.module.log.clear()
            if ok:
                self._pump()
        return cb

    def _internal_error(self, exc: Exception, k: int) -> None:
        traceback.print_exc()
        self._raise_fault(f'internal error at step {k}: {type(exc).__name__}: {exc}', step=k)

    def _pump(self) -> None:
        if self.done or self.fault:
            return
        try:
            outs = self.module.produce()
        except Exception as exc:  # noqa: BLE001 - a failing core stops the run, named
            self._internal_error(exc, self.module.watermark_step())
        for name, arr in outs:
            if name == 'clock':
                t = int(arr[0]['clock']['sec']) * 1_000_000_000 + int(arr[0]['clock']['nanosec'])
            else:
                t = self.ctx.clock.t_ns(int(arr[0]['step']))
            self.outs[name].publish(t, arr)
        if outs:
            self._progress()

    def finished(self) -> bool:
        return self.module.finished()

    def watermark_ns(self) -> int:
        return self.ctx.clock.t_ns(self.module.watermark_step())

    def waiting_for(self):
        return [(self.inp[e].topic, k) for e, k in self.module.waiting_for()]


main = main_for(LinkDelayNode)
