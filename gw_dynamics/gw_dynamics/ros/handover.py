"""The in-process hand-over of per-step messages between the nodes of one process."""
from __future__ import annotations

from collections import deque
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from gw_dynamics.ros.ports_node import Input, Output


class IntraProcess:
    """Per-step messages between nodes of one process (the composed layout), handed over in
    the process as rclcpp's intra-process communication does, instead of through DDS.

    After every node of the process is built, :meth:`link` connects each per-step input to
    the outputs of the same topic and type in the process: the input's DDS subscription is
    removed and the outputs give it their records directly (read-only, the values of the
    bytes they record and would publish) through a FIFO queue. The publishing callback
    drains a first batch; the rest continues in executor tasks, one per batch, so a chain of
    steps never nests and the nodes' timers (watchdog, progress) run between batches. The
    outputs still publish on DDS whenever anything outside the process subscribes (``ros2
    topic echo``, a foreign recorder, a live viewer; looked up on the node's 20 Hz timer and
    every quarter second in ``Output.publish``), and event
    outputs always do. Inputs with no publisher in the process (a player, a node elsewhere)
    stay on DDS; a linked input no longer hears a publisher outside the process on the same
    topic (the composed layout has none). The lockstep keys every message by its step, so
    the data are the same as through DDS (tests compare the layouts byte by byte).
    """
    BATCH = 64                              # deliveries per executor event

    def __init__(self):
        self.outputs: dict[str, list[Output]] = {}
        self.inputs: dict[str, list[Input]] = {}
        self.queue: deque = deque()
        self.draining = False
        self.executor = None

    def link(self, executor) -> int:
        """Connect the inputs to the outputs of this process; returns the topics linked."""
        n = 0
        for topic, outs in self.outputs.items():
            types = {o.codec.type for o in outs}
            ins = [i for i in self.inputs.get(topic, [])
                   if not i.local and {i.codec.type} == types]
            if not ins:
                continue
            for i in ins:
                i.node.destroy_subscription(i.sub)
                i.local = True
            for o in outs:
                o.local.extend(ins)
                o.observed = o.pub.get_subscription_count() > 0
            n += 1
        self.executor = executor
        return n

    def deliver(self, inputs, stamp_ns: int, rec) -> None:
        for i in inputs:
            self.queue.append((i, stamp_ns, rec))
        if not self.draining:
            self.drain()

    def drain(self) -> None:
        if self.draining:
            return
        self.draining = True
        q = self.queue
        try:
            for _ in range(self.BATCH):
                if not q:
                    break
                inp, stamp, rec = q.popleft()
                inp.accept(stamp, rec)
        finally:
            self.draining = False
        if q:
            self.executor.create_task(self.drain)   # the rest after the executor's other events


INTRA = IntraProcess()
