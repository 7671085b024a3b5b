"""The node that runs one module (:class:`gw_dynamics.framework.module.Module`): the ROS
wrapper of every numeric core (robot_localization's core/wrapper split)."""
from __future__ import annotations

import time
import traceback

from gw_dynamics.framework import checkpoint as CK, params as P, registry
from gw_dynamics.framework.constants import sc_index
from gw_dynamics.framework.module import Module, null_step
from gw_dynamics.ros.step_node import NodeFault, StepNode, service_timers


def spacecraft_of(node) -> int:
    """Spacecraft index of a node: parameter ``spacecraft_id`` or its namespace ``/sc_x``."""
    sc = P.get_str(node.params, 'spacecraft_id', '')
    if not sc:
        ns = node.get_namespace().strip('/')
        if not ns.startswith('sc_'):
            raise P.ConfigError(f'{node.fqn}: cannot tell the spacecraft: set parameter '
                                "'spacecraft_id' or run it in namespace /sc_a, /sc_b or /sc_c")
        sc = ns[3:]
    return sc_index(sc)


def build_module(node, per_spacecraft: bool) -> Module:
    """The node's module, built from its parameters and prepared (compiled kernels, models);
    a bad parameter or a failed preparation is a NodeFault naming the node."""
    try:
        sc = spacecraft_of(node) if per_spacecraft else None
        module = node.MODULE(node.params, sc, node.ctx)
    except (P.ConfigError, ValueError, KeyError) as exc:
        raise NodeFault(node.fqn, f'bad parameters: {exc}') from None
    try:
        module.prepare()
    except Exception as exc:  # noqa: BLE001 - named, not a parameter error
        raise NodeFault(node.fqn, f'could not prepare the {node.MODULE.ROLE} module '
                        f'(compiled kernels, models): {type(exc).__name__}: {exc}') from None
    return module


class ModuleNode(StepNode):
    """A node that runs one :class:`gw_dynamics.framework.module.Module`: its ports become the node's
    inputs and outputs; each output record is published stamped with its step's time."""

    MODULE: type[Module]
    NEEDS_SPACECRAFT = True

    def __init__(self, *, cli_args=None):
        if not self.MODULE.LOCKSTEP:
            raise TypeError(f'{self.MODULE.__name__} is a streaming module: run it in a '
                            'StreamModuleNode')
        self.TIME_MASTER = self.MODULE.TIME_MASTER
        super().__init__(self.MODULE.ROLE, cli_args=cli_args)
        self.module = build_module(self, self.NEEDS_SPACECRAFT)
        # the flight software's nodes checkpoint their module (a killed one is restarted
        # from there); the truth's stand for physics, never restarted
        if self.MODULE.ROLE in registry.flight_roles() and self.shard is not None:
            self._ckpt_every = self.ctx.checkpoint_steps
        if self._ckpt is not None:
            self._restore(self._ckpt)
        for port in self.module.inputs():
            self.add_input(port.topic, port.type, name=port.name, offset=port.offset)
        self.outs = {port.name: self.add_output(port.topic, port.type, frame_id=port.frame_id,
                                                event=port.event, required=port.required)
                     for port in self.module.outputs()}
        self._t_wall0 = None

    def _state(self) -> bytes:
        return CK.snapshot(self.module)

    def _restore(self, ck: CK.Checkpoint) -> None:
        try:
            module = ck.module()
        except CK.CheckpointError as exc:
            raise NodeFault(self.fqn, f'cannot restart: {exc}') from None
        if type(module) is not type(self.module):
            raise NodeFault(self.fqn, f'cannot restart: its checkpoint holds a '
                            f'{type(module).__name__}, not a {type(self.module).__name__}')
        self.module = module
        self.next_step = ck.next_step

    def begin(self) -> None:
        self._t_wall0 = time.monotonic()
        self._emit(self.module.begin())

    def step(self, k: int, msgs: dict) -> None:
        if self.ctx.null_modules:
            self._emit(null_step(self.module, k))
            return
        self._emit(self.module.step(k, msgs))

    def _emit(self, outs: dict) -> None:
        log = self.module.log
        if log:
            for line in log:
                self.get_logger().error(line)
            log.clear()
        for name, value in outs.items():
            for arr in (value if isinstance(value, list) else (value,)):
                k = int(arr[0]['step'])
                if self.ctx.realtime and self.TIME_MASTER and self._t_wall0 is not None:
                    wait = self._t_wall0 + k * self.ctx.clock.dt_s - time.monotonic()
                    if wait > 0:
                        service_timers()          # the process's nodes' periodic work first
                        wait = self._t_wall0 + k * self.ctx.clock.dt_s - time.monotonic()
                    if wait > 0:
                        time.sleep(wait)          # pacing only: the data do not depend on it
                self.outs[name].publish(self.ctx.clock.t_ns(k), arr)


class StreamModuleNode(StepNode):
    """A node that runs one *streaming* module (``LOCKSTEP = False``, the link delay): every
    message is handed to the module as it arrives (``step(k, {port: record})``) and whatever
    the module can then compute, of any step, is published at once, stamped by the module
    (:meth:`Module.stamp_ns`). Progress, the watchdog's wait and the end come from the
    module's :meth:`~Module.finished`, :meth:`~Module.watermark_step` and
    :meth:`~Module.waiting_for`."""

    MODULE: type[Module]

    def __init__(self, *, cli_args=None):
        if self.MODULE.LOCKSTEP:
            raise TypeError(f'{self.MODULE.__name__} is a lockstep module: run it in a '
                            'ModuleNode')
        super().__init__(self.MODULE.ROLE, cli_args=cli_args)
        self.module = build_module(self, False)
        self.inp = {port.name: self.add_input(port.topic, port.type, name=port.name,
                                              callback=self._make_cb(port.name))
                    for port in self.module.inputs()}
        self.outs = {port.name: self.add_output(port.topic, port.type, frame_id=port.frame_id,
                                                required=port.required)
                     for port in self.module.outputs()}

    def _make_cb(self, name: str):
        def cb(k, rec):
            if self.done or self.fault:
                return
            try:
                outs = self.module.step(k, {name: rec})
            except Exception as exc:  # noqa: BLE001 - a failing core stops the run, named
                traceback.print_exc()
                self._raise_fault(f'internal error at step {k}: {type(exc).__name__}: {exc}',
                                  step=k)
            for line in self.module.log:
                self.get_logger().error(line)
            self.module.log.clear()
            for port, arrs in outs.items():
                for arr in arrs:
                    self.outs[port].publish(self.module.stamp_ns(port, arr), arr)
            if outs:
                self._progress()
        return cb

    def _pump(self) -> None:
        """Nothing to do between messages: the module steps as each one arrives."""

    def finished(self) -> bool:
        return self.module.finished()

    def _shard_watermark(self) -> int:
        # outputs of the watermark's step may still come, on any topic, in arrival order:
        # the shard writes only what precedes them (its topics then stay in name order)
        return self.watermark_ns() - 1

    def watermark_ns(self) -> int:
        return self.ctx.clock.t_ns(self.module.watermark_step())

    def waiting_for(self):
        return [(self.inp[name].topic, k) for name, k in self.module.waiting_for()]
