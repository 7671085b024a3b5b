"""Recorder node: records the topics no node of the run records itself.

Every gw-pointing node writes what it publishes into its own shard (gw_dynamics.ros.ports_node.Output), which
is how the run's ~10^4 messages/s are recorded without loss. This node covers the rest of
the graph: any topic published by a process outside the run (a user's monitor, a
hardware-in-the-loop bridge, ...) is subscribed to as raw CDR when discovered and written
with the simulated time of the latest ``/clock`` as log time. ``run.record_exclude`` lists
topics never recorded (``/rosout``, ``/parameter_events`` by default). The node ends when
every node of the start gate has reported DONE on ``/gw/status``, or, once the run's end
began (a node reported DONE), has left the ROS graph for ``watchdog_timeout_s`` without its
DONE reaching this node (no node being restarted meanwhile): it waits for no status that
can no longer come (the launcher judges from the processes' ends and the shards how each
node ended).
"""
from __future__ import annotations

import struct
import time

from rclpy.qos import QoSProfile, ReliabilityPolicy, HistoryPolicy, DurabilityPolicy

from gw_msgs.msg import NodeStatus

from gw_dynamics.bag.codec import codec_for
from gw_dynamics.bag.msgdefs import full_type
from gw_dynamics.framework.params import get_str_list
from gw_dynamics.ros.executor_node import main_for
from gw_dynamics.ros.ports_node import QOS_STATUS_SUB, msg_class
from gw_dynamics.ros.step_node import STATUS_TOPIC, StepNode

DEFAULT_EXCLUDE = ['/rosout', '/parameter_events']


def gone_for_good(missing: set[str], present: set[str], gone_since: dict[str, float],
                  now: float, wait_s: float) -> bool:
    """Whether every node of ``missing`` has been absent from the graph (``present``: the
    nodes seen now) for ``wait_s``; ``gone_since`` (node -> when it was first seen absent,
    forgotten when it is back) is updated in place."""
    for f in missing:
        if f in present:
            gone_since.pop(f, None)
        else:
            gone_since.setdefault(f, now)
    return bool(missing) and all(f in gone_since and now - gone_since[f] >= wait_s
                                 for f in missing)


class RecorderNode(StepNode):
    ROLE = 'recorder'

    def __init__(self, *, cli_args=None):
        super().__init__('recorder', cli_args=cli_args)
        self.exclude = set(get_str_list(self.params, 'run.record_exclude', DEFAULT_EXCLUDE))
        self.run_nodes = set(self.ctx.start_gate)
        self.done_nodes: set[str] = set()
        self._gone_since: dict[str, float] = {}   # the end began: when a node left the graph
        self.subs = {}
        self.sim_ns = 0
        self.foreign_count = 0
        # every status kept until taken (the writers keep their last 20 each for a late
        # reader): a burst of the run's DONEs while this process is busy loses none
        self.create_subscription(NodeStatus, STATUS_TOPIC, self._on_status_msg,
                                 QOS_STATUS_SUB)
        self._scan = self.create_timer(1.0, self._discover)

    def _on_status_msg(self, msg: NodeStatus) -> None:
        if msg.state == NodeStatus.STATE_DONE:
            self.done_nodes.add(msg.node)
            if self.run_nodes - {self.fqn} <= self.done_nodes and not self.done:
                self._set_done()

    def _end_without_done(self) -> None:
        """The nodes the end waits for that left the graph (their process ended) and stayed
        away for the watchdog time: their DONE was lost on the way, not late."""
        if self.done or not self.done_nodes:
            return
        if self._restarting_somewhere():   # a restarted node is away while it loads
            self._gone_since.clear()
            return
        missing = self.run_nodes - {self.fqn} - self.done_nodes
        self._waiting = [f'the DONE status of {f}' for f in sorted(missing)]  # progress file
        present = {ns.rstrip('/') + '/' + n for n, ns in self.get_node_names_and_namespaces()}
        if gone_for_good(missing, present, self._gone_since, time.monotonic(),
                         self.ctx.watchdog_s):
            self.get_logger().warning(
                f'no DONE status from {", ".join(sorted(missing))}, gone from the graph for '
                f'{self.ctx.watchdog_s:.0f} s: taken as ended')
            self._set_done()

    def _discover(self) -> None:
        self._end_without_done()
        if self.done or self.shard is None:
            return
        for topic, types in self.get_topic_names_and_types():
            if topic in self.subs or topic in self.exclude or topic == STATUS_TOPIC or len(types) != 1:
                continue
            pubs = self.get_publishers_info_by_topic(topic)
            if not pubs:
                continue
            if any('_UNKNOWN_' in p.node_name or '_UNKNOWN_' in p.node_namespace for p in pubs):
                continue                         # discovery incomplete: look again later
            names = {(p.node_namespace.rstrip('/') + '/' + p.node_name) for p in pubs}
            if names & self.run_nodes:
                continue                         # recorded in-process by its run publisher
            typ = types[0]
            try:
                cls = msg_class(typ)
                self.shard.add_topic(topic, typ)
            except Exception as exc:  # noqa: BLE001 - an unknown type is reported, not fatal
                self.get_logger().warning(f'cannot record {topic} ({typ}): {exc}')
                self.subs[topic] = None
                continue
            qos = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE
                             if all(p.qos_profile.reliability == ReliabilityPolicy.RELIABLE for p in pubs)
                             else ReliabilityPolicy.BEST_EFFORT,
                             durability=DurabilityPolicy.VOLATILE)
            stamped = codec_for(typ).has_header
            self.subs[topic] = self.create_subscription(
                cls, topic, lambda data, t=topic, h=stamped: self._write(t, data, h), qos, raw=True)
            self.get_logger().info(f'recording foreign topic {topic} ({full_type(typ)})')

    def _write(self, topic: str, data: bytes, stamped: bool) -> None:
        if self.shard is not None and not self.done:
            if stamped and len(data) >= 12:
                sec, nsec = struct.unpack_from('<iI', data, 4)
                self.sim_ns = max(self.sim_ns, sec * 1_000_000_000 + nsec)
            self.shard.write(topic, self.sim_ns, data)
            self.shard.advance(self.sim_ns)
            self.foreign_count += 1

    # this node has no steps of its own
    def _pump(self) -> None:
        pass

    def finished(self) -> bool:
        return self.done

    def waiting_for(self):
        return []

    def watermark_ns(self) -> int:
        return self.sim_ns


main = main_for(RecorderNode)
