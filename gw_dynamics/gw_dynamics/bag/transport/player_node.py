"""Player node: feeds a recorded bag's input topics to live nodes (``scripts/replay.sh``).

The replayed nodes cannot tell the player from the live plant: it publishes the recorded
CDR bytes, unchanged, on the same topics with the same QoS, in the bag's order (log-time,
i.e. simulated-time order). Flow control is by simulated step, not wall time: the player
keeps at most ``replay.window_steps`` steps ahead of the slowest per-step output of the
replayed nodes (``replay.monitor``), so a replay runs as fast as the nodes allow without
queueing the whole bag in DDS; with ``run.realtime`` it also waits for the wall time of each
step. What it publishes is recorded in its shard (the replay's bag is complete: inputs and
outputs). Parameters (from the replay's overrides file):

- ``replay.bag``: the bag directory (or ``.mcap`` file) to play;
- ``replay.topics``: the topics to play (the replayed nodes' inputs no replayed node makes);
- ``replay.passthrough``: topics copied from the bag into the replay's bag without being
  published (what the metrics and reports need besides the inputs: the true state...);
- ``replay.monitor``: per-step outputs of the replayed nodes (flow control and the end);
- ``replay.window_steps``: how far ahead of them the player may run.
"""
from __future__ import annotations

import struct
import time
from types import SimpleNamespace

from gw_dynamics.bag.shards import bag_topics, read_bag
from gw_dynamics.framework.params import ConfigError, get_int, get_str, get_str_list
from gw_dynamics.framework.simtime import ns_to_s
from gw_dynamics.ros.executor_node import main_for
from gw_dynamics.ros.ports_node import QOS_STEP, QOS_STEP_REC, msg_class
from gw_dynamics.ros.step_node import NodeFault, StepNode


class PlayerNode(StepNode):
    ROLE = 'player'
    TIME_MASTER = True

    def __init__(self, *, cli_args=None):
        super().__init__('player', cli_args=cli_args)
        p = self.params
        try:
            self.bag = get_str(p, 'replay.bag')
            topics = get_str_list(p, 'replay.topics')
            passthrough = get_str_list(p, 'replay.passthrough', [])
            monitor = get_str_list(p, 'replay.monitor')
            self.window = get_int(p, 'replay.window_steps', 20, min=1)
        except ConfigError as exc:
            raise NodeFault(self.fqn, f'bad parameters: {exc}') from None
        info = bag_topics(self.bag)
        for t in topics + passthrough + monitor:
            if t not in info:
                raise NodeFault(self.fqn, f'topic {t} is not in {self.bag}')
        self.pubs = {}
        for topic in topics:
            self.pubs[topic] = self.create_publisher(msg_class(info[topic][0]), topic, QOS_STEP)
        # what run_nodes waits to be acknowledged before the process ends: the last inputs
        # must reach the nodes even if the player is done first
        self.outputs = [SimpleNamespace(pub=pub, required=False) for pub in self.pubs.values()]
        self._wall_blocked = False
        self.passthrough = set(passthrough)
        if self.shard:
            for topic in topics + passthrough:
                self.shard.add_topic(topic, info[topic][0], info[topic][1] or QOS_STEP_REC)
        self.done_step = {t: -1 for t in monitor}
        self.subs = [self.create_subscription(msg_class(info[topic][0]), topic,
                                              lambda d, t=topic: self._on_output(t, d),
                                              QOS_STEP, raw=True)
                     for topic in monitor]
        self.published = {t: 0 for t in topics}
        self._it = None
        self._next = None            # (topic, log_ns, data) read but not yet published
        self._exhausted = False
        self._t_wall0 = None

    # ------------------------------------------------------------------ feedback
    def _on_output(self, topic: str, data: bytes) -> None:
        sec, nsec = struct.unpack_from('<iI', data, 4)
        k = self.ctx.clock.step_of(sec * 1_000_000_000 + nsec)
        if k > self.done_step[topic]:
            self.done_step[topic] = k
        self._pump()

    def _slowest(self) -> int:
        return min(self.done_step.values()) if self.done_step else self.ctx.clock.n_steps

    # ------------------------------------------------------------------ StepNode API
    def begin(self) -> None:
        self._t_wall0 = time.monotonic()
        self._it = read_bag(self.bag, set(self.pubs) | self.passthrough)

    def _peek(self):
        if self._next is None and not self._exhausted:
            try:
                self._next = next(self._it)
            except StopIteration:
                self._exhausted = True
        return self._next

    def _pump(self) -> None:
        if not self.started or self.done or self.fault or self._it is None:
            return
        clock = self.ctx.clock
        n = clock.n_steps
        limit = min(self._slowest() + self.window, n - 1)
        wall_limit = n - 1
        if self.ctx.realtime:
            wall_limit = int((time.monotonic() - self._t_wall0) / clock.dt_s)
        limit_all = min(limit, wall_limit)
        self._wall_blocked = False
        while True:
            nxt = self._peek()
            if nxt is None:
                break
            topic, log_ns, data = nxt
            k = clock.step_of(log_ns)
            if k >= n:                       # beyond the replayed span (truncated replay)
                self._exhausted = True
                self._next = None
                break
            if k > limit_all:
                # waiting for the wall clock (realtime pacing), not for the nodes
                self._wall_blocked = k <= limit
                break
            if topic in self.pubs:
                self.pubs[topic].publish(data)
                self.published[topic] += 1
            if self.shard:
                self.shard.write(topic, log_ns, data)
            self._next = None
        if self.shard:
            nxt = self._peek()
            self.shard.advance(nxt[1] if nxt is not None else clock.duration_ns)
        k_done = self._slowest() + 1
        if k_done > self.next_step:
            self.next_step = min(k_done, n)
            self._t_progress = time.monotonic()
        if self._exhausted and self._slowest() >= n - 1 and not self.done:
            self.next_step = n
            self._set_done()

    def _on_timer(self) -> None:
        if self.started and not self.done and self.ctx.realtime:
            self._pump()
        super()._on_timer()

    def _matched(self) -> bool:
        return all(p.get_subscription_count() > 0 for p in self.pubs.values()) and \
            all(s.get_publisher_count() > 0 for s in self.subs)

    def _unmatched(self) -> list[str]:
        out = [f'{t} (no subscriber)' for t, p in self.pubs.items() if p.get_subscription_count() == 0]
        out += [f'{s.topic_name} (no publisher)' for s in self.subs if s.get_publisher_count() == 0]
        return out

    def waiting_for(self):
        if self._exhausted and not self.done_step:
            return []
        slow = self._slowest()
        return [(t, k + 1) for t, k in self.done_step.items() if k == slow]

    def _paced(self) -> bool:
        # the watchdog is off only while the player itself waits for wall time
        return self.ctx.realtime and self._wall_blocked

    def finished(self) -> bool:
        return self.done

    def watermark_ns(self) -> int:
        nxt = self._next
        return nxt[1] if nxt is not None else self.ctx.clock.duration_ns

    def describe(self) -> str:
        return (f'played {sum(self.published.values())} messages up to '
                f't={ns_to_s(self.ctx.clock.t_ns(self.next_step)):.1f} s')


main = main_for(PlayerNode)
