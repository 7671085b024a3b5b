"""Ports of a step node: per-step outputs published as fast-encoded CDR and recorded into
the node's shard in the same breath, event outputs (status, events), per-step inputs keyed by
the step their stamp names, and the QoS every one of them uses."""
from __future__ import annotations

import importlib
import time
from typing import TYPE_CHECKING, Any, Callable

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from gw_dynamics.bag.codec import codec_for
from gw_dynamics.bag.msgdefs import full_type
from gw_dynamics.bag.shards import qos_profile
from gw_dynamics.framework.process import UNINTERRUPTED
from gw_dynamics.framework.simtime import ns_to_s
from gw_dynamics.ros.handover import INTRA

if TYPE_CHECKING:
    from gw_dynamics.ros.step_node import StepNode

QOS_STEP = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)
QOS_EVENT = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL)
QOS_STATUS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=20,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)
# the status topic's readers keep every sample: a node that joins late (a restarted one)
# receives each writer's last 20 at once, 14 writers' worth; a reader of depth 20 would
# overwrite the oldest of them before its executor took them, the answers it waits for
# among them
QOS_STATUS_SUB = QoSProfile(history=HistoryPolicy.KEEP_ALL,
                            reliability=QOS_STATUS.reliability,
                            durability=QOS_STATUS.durability)
QOS_STEP_REC = [qos_profile('reliable', 'keep_all', 0, 'volatile')]
QOS_EVENT_REC = [qos_profile('reliable', 'keep_all', 0, 'transient_local')]
QOS_STATUS_REC = [qos_profile('reliable', 'keep_last', 20, 'transient_local')]


def msg_class(typename: str):
    pkg, _, t = full_type(typename).split('/')
    return getattr(importlib.import_module(f'{pkg}.msg'), t)



class Output:
    """A per-step (or event) topic published as fast-encoded CDR and recorded in-process."""

    def __init__(self, node: 'StepNode', topic: str, typename: str, *, frame_id: str = '',
                 event: bool = False, required: bool = True):
        self.node = node
        self.required = required and not event   # READY waits for a subscriber
        self.codec = codec_for(typename)
        if not self.codec.fast:
            raise TypeError(f'{typename} is not fast-encodable ({self.codec.why_not_fast})')
        qos = QOS_EVENT if event else QOS_STEP
        self.pub = node.create_publisher(msg_class(typename), topic, qos)
        self.topic = self.pub.topic_name
        self.frame_id = frame_id
        self.event = event
        self.count = 0
        self.local: list['Input'] = []      # subscribers in this process (IntraProcess.link)
        self.observed = False               # with local subscribers: any outside (on DDS)?
        self._observed_next = 0.0           # when to look again (wall, monotonic)
        if node.shard:
            node.shard.add_topic(self.topic, typename, QOS_EVENT_REC if event else QOS_STEP_REC)
        INTRA.outputs.setdefault(self.topic, []).append(self)

    def new(self):
        """A fresh (1,) record array with the definition's defaults; fill ``arr[0][...]``."""
        return self.codec.template(self.frame_id)

    def publish(self, stamp_ns: int, arr) -> bytes:
        data = self.codec.encode(stamp_ns, arr, self.frame_id)
        node = self.node
        # on DDS unless every subscriber is in this process (then only for those outside it)
        with UNINTERRUPTED:
            # a restarted node's rebuild: what its earlier life recorded (and so published)
            # is checked and counted, neither published nor written again
            if node._rebuild is not None and node._rebuilt_already(self.topic, stamp_ns, data):
                self.count += 1
                return data
            if self.local and not self.event:
                # a subscriber outside the process may come at any time (a live viewer): look
                # every quarter second here, not only on the node's timer (which a paced run,
                # sleeping in its callbacks, can hold off)
                now = time.monotonic()
                if now >= self._observed_next:
                    self.observed = self.pub.get_subscription_count() > 0
                    self._observed_next = now + 0.25
            if not self.local or self.observed or self.event:
                self.pub.publish(data)
            if node.shard:
                node.shard.write(self.topic, stamp_ns, data)
            self.count += 1
        if self.local:
            # the record itself, read-only as a decoded one is (the values the bytes carry)
            arr.flags.writeable = False
            INTRA.deliver(self.local, stamp_ns, arr[0])
        return data





class EventOutput:
    """A topic published now and then (status, events): fast-encoded like :class:`Output`
    (zeroed padding: the same bytes every run), strings given per message."""

    def __init__(self, node: 'StepNode', topic: str, typename: str, qos=QOS_EVENT,
                 qos_rec=QOS_EVENT_REC):
        self.node = node
        self.codec = codec_for(typename)
        self.pub = node.create_publisher(msg_class(typename), topic, qos)
        self.topic = self.pub.topic_name
        self.count = 0
        if node.shard:
            node.shard.add_topic(self.topic, typename, qos_rec)

    def publish(self, stamp_ns: int, strings: dict, values: dict, frame_id: str = '') -> None:
        arr = self.codec.template(frame_id, strings)
        for k, v in values.items():
            arr[0][k] = v
        data = self.codec.encode(stamp_ns, arr, frame_id)
        with UNINTERRUPTED:
            self.pub.publish(data)
            if self.node.shard:
                self.node.shard.write(self.topic, stamp_ns, data)
            self.count += 1


class Input:
    """Messages of one topic, keyed by step. ``offset`` -1 means step k needs the message of
    step k-1 (none for k = 0)."""

    def __init__(self, node: 'StepNode', topic: str, typename: str, *, offset: int = 0,
                 required: bool = True, name: str | None = None,
                 callback: Callable | None = None):
        self.node = node
        self.codec = codec_for(typename)
        self.offset = offset
        self.required = required
        self.buffer: dict[int, Any] = {}
        self.callback = callback
        self.sub = node.create_subscription(msg_class(typename), topic, self._on_raw, QOS_STEP,
                                            raw=True)
        self.topic = self.sub.topic_name
        self.name = name or topic.rsplit('/', 1)[-1]
        self.received = 0
        self.rejected = 0
        # a restart in the run (ours, or of this topic's publisher): a message of a step we
        # have had already is a repeat of the rebuild, dropped and counted
        self.repeats_expected = False
        self.repeated = 0
        self.local = False                  # fed in the process by IntraProcess, not DDS
        INTRA.inputs.setdefault(self.topic, []).append(self)

    def _on_raw(self, data: bytes) -> None:
        try:
            stamp, _, rec = self.codec.decode(data)
        except ValueError as exc:
            self.rejected += 1
            self.node.get_logger().error(f'rejected message on {self.topic}: {exc}')
            return
        self.accept(stamp, rec)

    def accept(self, stamp: int, rec) -> None:
        """A message of this topic (decoded, or handed over in the process): keyed by its
        step, checked against it, buffered; the node steps when it can."""
        node = self.node
        try:
            k = node.ctx.clock.step_of(stamp)
            if 'step' in rec.dtype.names and int(rec['step']) != k:
                raise ValueError(f'step field {int(rec["step"])} does not match the stamp '
                                 f'{ns_to_s(stamp):.3f} s (step {k})')
        except ValueError as exc:
            self.rejected += 1
            node.get_logger().error(f'rejected message on {self.topic}: {exc}')
            return
        self.received += 1
        if self.callback is not None:
            self.callback(k, rec)
            return
        if self.repeats_expected and (k + (-self.offset) < node.next_step or k in self.buffer):
            self.repeated += 1
            return
        if k + (-self.offset) < node.next_step:
            self.rejected += 1
            node.get_logger().error(
                f'rejected message on {self.topic} for step {k} (t={ns_to_s(stamp):.3f} s): '
                f'step already processed (next is {node.next_step}); late or repeated')
            return
        if k in self.buffer:
            self.rejected += 1
            node.get_logger().error(
                f'rejected repeated message on {self.topic} for step {k}; keeping the first')
            return
        self.buffer[k] = rec
        node._pump()

    def ready(self, k: int) -> bool:
        s = k + self.offset
        return s < 0 or not self.required or s in self.buffer

    def take(self, k: int):
        return self.buffer.pop(k + self.offset, None)
