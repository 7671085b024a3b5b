"""The step node every gw-pointing node is built on (rclpy is imported in ``gw_dynamics.ros``
and the ``*_node`` adapters only).

A :class:`StepNode` is event driven: it declares per-step *inputs* (topics whose messages
carry the simulated stamp of a step) and *outputs*; the framework keys every arriving
message by its step, and calls :meth:`StepNode.step` once for each step, in order, as soon
as every required input of that step has arrived. Nothing depends on arrival order or wall
time, so a run's data is the same in any process layout and under any load.

Also here: parameters (read from the ``--params-file`` files into nested dicts for the
numeric cores), fast publishing through :mod:`gw_dynamics.bag.codec`, in-process recording into
the node's MCAP shard (:mod:`gw_dynamics.bag.shards`), the start gate (time masters wait until every
node of the run reports READY on ``/gw/status``), the wall-clock watchdog that names the topic
a stalled node waits on, progress files for the launcher, and an orderly shutdown.
"""
from __future__ import annotations

import json
import os
import time
import traceback
import weakref
from pathlib import Path
from typing import Any, Callable

from rclpy.node import Node

from gw_msgs.msg import NodeStatus

from gw_dynamics.bag.shards import ShardWriter, iter_mcap_tolerant
from gw_dynamics.framework import checkpoint as CK, params as P
from gw_dynamics.framework.constants import publisher_of
from gw_dynamics.framework.module import RunInfo
from gw_dynamics.framework.outdir import atomic_write_text
from gw_dynamics.framework.simtime import ns_to_s
from gw_dynamics.ros.ports_node import (QOS_STATUS, QOS_STATUS_REC, QOS_STATUS_SUB, EventOutput,
                                        Input, Output)

STATUS_TOPIC = '/gw/status'
# the step nodes of this process (service_timers)
_PROCESS_NODES: 'weakref.WeakSet[StepNode]' = weakref.WeakSet()


def service_timers() -> None:
    """Run the periodic work (start gate, progress file, watchdog, outside subscribers) of
    every step node of this process whose timer period has passed. A paced run (``--realtime``)
    sleeps inside its time master's callback and keeps the process's chain of hand-overs busy,
    so the executor would hold the nodes' timers off for the whole run."""
    now = time.monotonic()
    for n in list(_PROCESS_NODES):
        # started ones only: opening the start gate (begin, the first steps) stays the timer's
        if n.started and now - n._t_timer >= 0.05:
            n._on_timer()


class NodeFault(RuntimeError):
    """A node must stop the run (watchdog, bad configuration, internal error)."""

    def __init__(self, node: str, message: str, topic: str = '', step: int = -1):
        super().__init__(message)
        self.node, self.topic, self.step = node, topic, step



class StepNode(Node):
    """Base class of the gw-pointing nodes. Subclasses declare inputs/outputs in
    ``__init__`` and implement :meth:`step` (and :meth:`begin` for time masters)."""

    ROLE = 'node'
    TIME_MASTER = False

    def __init__(self, default_name: str, *, cli_args: list[str] | None = None):
        super().__init__(default_name, cli_args=cli_args,
                         use_global_arguments=cli_args is None,
                         allow_undeclared_parameters=True,
                         automatically_declare_parameters_from_overrides=True)
        self.fqn = self.get_fully_qualified_name()
        try:
            self.params = P.unflatten({name: prm.value for name, prm in self._parameters.items()
                                       if name != 'use_sim_time'})
            self.ctx = RunInfo(self.params)
        except (P.ConfigError, ValueError) as exc:
            raise NodeFault(self.fqn, f'bad parameters: {exc}') from None
        # a restarted life (framework.checkpoint): the last checkpoint, and what the earlier
        # lives recorded after it (the rebuild checks its outputs against that)
        self.generation = self.ctx.generation
        self._ckpt: CK.Checkpoint | None = None
        self._rebuild: CK.Rebuild | None = None
        self._rebuild_wait: set[str] | None = None  # nodes whose FLUSHED answer it awaits
        self._rebuild_from = 0
        self._ckpt_every = 0                        # set by nodes that checkpoint
        self.shard = None
        base_counts = None
        if self.generation:
            if not (self.ctx.record and self.ctx.run_dir is not None):
                raise NodeFault(self.fqn, 'a restarted node needs the run\'s recording '
                                '(its inputs and its earlier life are read from the shards)')
            base_counts = self._prepare_rebuild()
        if self.ctx.record and self.ctx.run_dir is not None:
            self.shard = ShardWriter(CK.shard_path(self.ctx.run_dir, self.fqn, self.generation),
                                     self.fqn, base_counts=base_counts)
        self.inputs: list[Input] = []
        self.outputs: list[Output] = []
        self.event_outputs: list[EventOutput] = []   # the status topic's and the events'
        self.next_step = 0
        self.started = not self.TIME_MASTER
        self.ready_sent = False
        self.done = False
        self.closed = False            # shard closed: everything this node has is on disk
        self.fault: NodeFault | None = None
        self.on_done: Callable[[], None] | None = None   # run_nodes: every node done yet?
        self._t_created = time.monotonic()
        self._t_progress = time.monotonic()
        self._t_progress_file = 0.0
        self._progress_dir_made = False
        self.wall_started: float | None = None      # time.time() at the start gate / first step
        self._waits: list[tuple[str, int]] = []     # running: (topic, step) it waits for
        self._waiting: list[str] = []               # start-up: the gate's missing nodes or
                                                    # the topics not yet connected
        self.wall_done: float | None = None
        self._gate_seen: dict[str, int] = {}
        self._status = EventOutput(self, STATUS_TOPIC, 'gw_msgs/NodeStatus', QOS_STATUS,
                                   QOS_STATUS_REC)
        self.event_outputs.append(self._status)
        # every node listens to the run's status topic: time masters for the start gate, all
        # of them for a node of another run on the same domain
        self._status_sub = self.create_subscription(NodeStatus, STATUS_TOPIC, self._on_status,
                                                    QOS_STATUS_SUB)
        self._timer = self.create_timer(0.05, self._on_timer)
        self._t_timer = 0.0
        _PROCESS_NODES.add(self)

    # ------------------------------------------------------------------ restart
    def _prepare_rebuild(self) -> dict[str, int]:
        """A restarted life: load the last checkpoint and read the earlier lives' shards;
        returns the published totals the new shard starts from."""
        run_dir = self.ctx.run_dir
        try:
            self._ckpt = CK.read(CK.checkpoint_path(run_dir, self.fqn), self.fqn, self.ctx.run_id)
        except CK.CheckpointError as exc:
            raise NodeFault(self.fqn, f'cannot restart: {exc}') from None
        before = dict(self._ckpt.published) if self._ckpt else {}
        self._rebuild_from = self._ckpt.next_step if self._ckpt else 0
        # per topic, the messages the earlier lives recorded (their shards in order: each
        # life wrote what its predecessors' lacked); the first `before` of them precede the
        # checkpoint
        seen: dict[str, int] = {}
        after: dict[str, list] = {}
        for path in CK.node_shards(run_dir, self.fqn):
            if CK.shard_key(path)[1] >= self.generation:
                continue
            for _, ch, msg in iter_mcap_tolerant(path):
                n = seen[ch.topic] = seen.get(ch.topic, 0) + 1
                if n > before.get(ch.topic, 0):
                    after.setdefault(ch.topic, []).append((msg.log_time, bytes(msg.data)))
        counts = dict(before)
        # the earlier lives' own status records after the checkpoint are kept as they are
        status = after.pop(STATUS_TOPIC, [])
        if status:
            counts[STATUS_TOPIC] = counts.get(STATUS_TOPIC, 0) + len(status)
        self._rebuild = CK.Rebuild(after)
        return counts

    def _restore(self, ck: CK.Checkpoint) -> None:
        """Subclasses that checkpoint: take the checkpoint's state."""
        raise NodeFault(self.fqn, f'{type(self).__name__} cannot restore a checkpoint')

    def _state(self) -> bytes:
        """Subclasses that checkpoint: their state's bytes (CK.snapshot of the module)."""
        raise NotImplementedError

    def _checkpoint(self) -> None:
        """Every message of the steps before next_step to the disk, then the checkpoint."""
        if self.shard is None:
            return
        try:
            self.shard.flush(self._shard_watermark())
            CK.write(CK.checkpoint_path(self.ctx.run_dir, self.fqn),
                     CK.Checkpoint(self.fqn, self.ctx.run_id, self.next_step, self.generation,
                                   dict(self.shard.counts), self._state()))
        except OSError as exc:        # a full disk: the run goes on, a restart would rebuild
            self.get_logger().warning(  # from the previous checkpoint (its shard says more)
                f'checkpoint at step {self.next_step} not written: {exc}')

    def _rebuilt_already(self, topic: str, stamp_ns: int, data: bytes) -> bool:
        """During a rebuild: True for a message the earlier lives recorded (checked, and
        counted: neither published nor written again); a different one fails the rebuild."""
        if topic == STATUS_TOPIC:
            return False
        try:
            seen = self._rebuild.match(topic, stamp_ns, data)
        except CK.CheckpointError as exc:
            self._raise_fault(f'failed rebuild after a restart: {exc}', topic=topic)
        if seen:
            self.shard.count_only(topic)
        return seen

    def _rebuild_progress(self) -> None:
        rb = self._rebuild
        if rb is not None and self._rebuild_wait is not None and not self._rebuild_wait \
                and rb.pending() == 0:
            self._rebuild = None
            msg = (f'restarted (life {self.generation}): rebuilt steps {self._rebuild_from}-'
                   f'{self.next_step - 1} from the checkpoint of step {self._rebuild_from}, '
                   f'{rb.matched} outputs identical to its earlier life\'s; rejoined the lockstep')
            self.get_logger().info(msg)
            self._note_restart({'rebuilt_from_step': self._rebuild_from,
                                'rejoined_at_step': self.next_step, 'identical': rb.matched,
                                'wall_rejoined': time.time()})

    def _rebuild_waiting(self) -> list[str]:
        """What a restarted life still waits for before it rebuilds (the progress file's
        'waiting': the launcher's diagnosis quotes it)."""
        return [f'the FLUSHED answer of {n} to its restart' for n in sorted(self._rebuild_wait or ())]

    def _note_restart(self, info: dict) -> None:
        """The restart's record (RUN/.run/restarts/<node>.json, the supervisor's), updated."""
        p = CK.restart_record_path(self.ctx.run_dir, self.fqn)
        try:
            d = json.loads(p.read_text())
            d.setdefault('lives', [{}])
            d['lives'][-1].update(info)
            atomic_write_text(p, json.dumps(d, indent=1))
        except (OSError, ValueError):
            pass

    def _load_inputs(self) -> None:
        """A restarted life: the inputs of the steps from the checkpoint on, read from their
        publishers' shards (flushed on our request), in step order."""
        for inp in self.inputs:
            pub = publisher_of(inp.topic)
            first = self.next_step + inp.offset
            t0 = self.ctx.clock.t_ns(max(first, 0))
            for path in CK.node_shards(self.ctx.run_dir, pub) if pub else []:
                for _, ch, msg in iter_mcap_tolerant(path):
                    if ch.topic == inp.topic and msg.log_time >= t0:
                        inp._on_raw(bytes(msg.data))
        self._pump()

    def _restarting_somewhere(self) -> bool:
        """A node of the run is being restarted (CK.restart_under_way): waits then are the
        restart's, not a stall."""
        return CK.restart_under_way(self.ctx.run_dir, time.time(), self.ctx.startup_s,
                                    self.ctx.watchdog_s)

    # ------------------------------------------------------------------ declarations
    def add_output(self, topic, typename, **kw) -> Output:
        o = Output(self, topic, typename, **kw)
        self.outputs.append(o)
        return o

    def add_event_output(self, topic, typename) -> EventOutput:
        o = EventOutput(self, topic, typename)
        self.event_outputs.append(o)
        return o

    def add_input(self, topic, typename, **kw) -> Input:
        i = Input(self, topic, typename, **kw)
        self.inputs.append(i)
        return i

    # ------------------------------------------------------------------ subclass API
    def step(self, k: int, msgs: dict[str, Any]) -> None:
        raise NotImplementedError

    def begin(self) -> None:
        """Time masters: publish what opens step 0."""

    def waiting_for(self) -> list[tuple[str, int]]:
        """(topic, step) of the inputs the next step still misses (for the watchdog)."""
        k = self.next_step
        return [(i.topic, k + i.offset) for i in self.inputs if not i.ready(k)]

    def watermark_ns(self) -> int:
        """No later publication of this node will be stamped before this time."""
        return self.ctx.clock.t_ns(self.next_step)

    def finished(self) -> bool:
        return self.next_step >= self.ctx.clock.n_steps

    # ------------------------------------------------------------------ machinery
    def _pump(self) -> None:
        if not self.started or self.done or self.fault:
            return
        n = self.ctx.clock.n_steps
        progressed = False
        while self.next_step < n and all(i.ready(self.next_step) for i in self.inputs):
            k = self.next_step
            msgs = {i.name: i.take(k) for i in self.inputs}
            try:
                self.step(k, msgs)
            except NodeFault:
                raise
            except Exception as exc:  # noqa: BLE001 - a failing core stops the run, named
                traceback.print_exc()
                self._raise_fault(f'internal error at step {k}: {type(exc).__name__}: {exc}',
                                  step=k)
            self.next_step = k + 1
            progressed = True
            if self._ckpt_every and self.next_step % self._ckpt_every == 0 \
                    and self._rebuild is None:
                self._checkpoint()
        if progressed:
            if self._rebuild is not None:
                self._rebuild_progress()
            self._progress()

    def _progress(self) -> None:
        self._t_progress = time.monotonic()
        if self.finished() and not self.done:
            self._set_done()
        if self.shard:
            self.shard.advance(self._shard_watermark())

    def _shard_watermark(self) -> int:
        """What the shard may write up to: every message up to the watermark."""
        return self.watermark_ns()

    def _set_done(self) -> None:
        self.done = True
        self.wall_done = time.time()
        if self.on_done is not None:
            self.on_done()
        self._send_status(NodeStatus.STATE_DONE, 'processed the final step')
        self._write_progress(force=True)

    def _status_stamp(self) -> int:
        k_last = max(min(self.next_step, self.ctx.clock.n_steps) - 1, 0)
        stamp = self.ctx.clock.t_ns(k_last)
        if self.shard:
            stamp = max(stamp, self.shard.watermark_ns)
        return stamp

    def _send_status(self, state: int, message: str = '', topic: str = '',
                     step: int | None = None) -> None:
        self._status.publish(self._status_stamp(), {'node': self.fqn, 'run_id': self.ctx.run_id,
                                                    'topic': topic, 'message': message},
                             {'state': state, 'step': self.next_step if step is None else step})

    def _on_status(self, msg: NodeStatus) -> None:
        if self.ctx.run_id and msg.run_id != self.ctx.run_id:
            if not self.fault and not self.done:
                domain = os.environ.get('ROS_DOMAIN_ID', '0')
                self._raise_fault(
                    f'{msg.node} of another run (run id {msg.run_id or "none"}; this run is '
                    f'{self.ctx.run_id}) publishes on ROS domain {domain}: two runs on one '
                    'domain would consume each other\'s messages; give each run its own '
                    '--domain-id (or leave it out: run.sh picks a free one)', topic=STATUS_TOPIC)
            return
        if self.TIME_MASTER and msg.state == NodeStatus.STATE_READY:
            self._gate_seen[msg.node] = 1
        elif msg.state == NodeStatus.STATE_RESTARTED and msg.node != self.fqn:
            # a restarted node rebuilds from the shards: ours to the disk, then say so; its
            # rebuilt messages may repeat what we have (dropped without a word)
            for i in self.inputs:
                if publisher_of(i.topic) == msg.node:
                    i.repeats_expected = True
            if self.shard and not self.closed:
                self.shard.flush(self._shard_watermark())
            self._status.publish(self._status_stamp(), {
                'node': self.fqn, 'run_id': self.ctx.run_id, 'topic': msg.node,
                'message': f'shard flushed for the restart of {msg.node}'},
                {'state': NodeStatus.STATE_FLUSHED, 'step': msg.step})
        elif msg.state == NodeStatus.STATE_FLUSHED and msg.topic == self.fqn and \
                self._rebuild_wait is not None and msg.step == self.generation:
            self._rebuild_wait.discard(msg.node)
            self._waiting, self._waits = self._rebuild_waiting(), []
            if not self._rebuild_wait:
                self._load_inputs()

    def _matched(self) -> bool:
        return not self._unmatched()

    def _unmatched(self) -> list[str]:
        out = [f'{o.topic} (no subscriber)' for o in self.outputs
               if o.required and not getattr(o, 'local', None) and o.pub.get_subscription_count() == 0]
        out += [f'{i.topic} (no publisher)' for i in self.inputs
                if not i.local and i.sub.get_publisher_count() == 0]
        return out

    def _on_timer(self) -> None:
        self._t_timer = time.monotonic()
        if self.fault or self.done:
            return
        for o in self.outputs:
            if getattr(o, 'local', None):   # handed over in the process: anyone outside?
                o.observed = o.pub.get_subscription_count() > 0
        now = time.monotonic()
        if not self.ready_sent and self._matched():
            self.ready_sent = True
            if self.generation:
                # every input's publisher flushes its shard, then we read our inputs there
                for i in self.inputs:
                    i.repeats_expected = True
                # from every node of the run (all of them then drop repeats of our rebuilt
                # messages without a word), its inputs' publishers first of all
                self._rebuild_wait = ({publisher_of(i.topic) for i in self.inputs} |
                                      set(self.ctx.start_gate)) - {None, self.fqn}
                self._send_status(NodeStatus.STATE_RESTARTED,
                                  f'restarted (life {self.generation}): rebuilding from the '
                                  f'checkpoint of step {self._rebuild_from}',
                                  step=self.generation)
                self._waiting, self._waits = self._rebuild_waiting(), []   # progress file
                if not self._rebuild_wait:
                    self._load_inputs()
            else:
                self._send_status(NodeStatus.STATE_READY, 'connected')
        if not self.started:
            missing = [g for g in self.ctx.start_gate if g not in self._gate_seen]
            # what the start-up waits for, in the progress file (the launcher prints it)
            self._waiting = missing if self.ready_sent else self._unmatched()
            self._write_progress()
            if self.ready_sent and not missing:
                self._waiting = []
                self.started = True
                self._t_progress = now
                self.get_logger().info('start gate open: every node of the run is ready')
                self.wall_started = time.time()
                self.begin()
                self._pump()
            elif now - self._t_created > self.ctx.startup_s:
                what = ', '.join(missing) if self.ready_sent else '; '.join(self._unmatched())
                self._raise_fault(f'start gate still closed after {self.ctx.startup_s:.0f} s: '
                                  f'not ready: {what}', topic=STATUS_TOPIC)
            return
        if not self.ready_sent:
            if now - self._t_created > self.ctx.startup_s:
                self._raise_fault('not connected after %.0f s: %s' % (
                    self.ctx.startup_s, '; '.join(self._unmatched())))
            return
        if not self._rebuild_wait and now - self._t_progress_file >= 0.5:
            # the inputs the next step misses (the launcher's diagnosis of a silent node)
            self._waits = self.waiting_for()
            self._waiting = [f'{t} (step {k})' for t, k in self._waits]
        self._write_progress()
        if self._rebuild_wait and now - self._t_created > self.ctx.startup_s:
            self._raise_fault(
                f'restart: no answer to its RESTARTED status after {self.ctx.startup_s:.0f} s '
                f'from {", ".join(sorted(self._rebuild_wait))}', topic=STATUS_TOPIC)
        # until this node has done the run's first two steps, the wait is the start-up: the
        # other nodes open their start gates at slightly different times, and a node's step 1
        # waits on the others' step 0, the step that loads what nothing loaded before (a
        # compiled kernel missing from the cache compiles there): the start-up timeout
        # applies, never the watchdog
        first = self.next_step <= 1 or self._rebuild is not None
        limit = self.ctx.startup_s if first else self.ctx.watchdog_s
        if now - self._t_progress > limit and not self._paced() and \
                not (now - self._t_progress < self.ctx.startup_s and self._restarting_somewhere()):
            waits = self.waiting_for()
            if waits:
                topic, k = waits[0]
                others = ''.join(f'; also {t} (step {s})' for t, s in waits[1:])
                self._raise_fault(
                    f'waited {now - self._t_progress:.1f} s (wall) for {topic} at step {k} '
                    f'(t={ns_to_s(self.ctx.clock.t_ns(max(k, 0))):.1f} s){others}',
                    topic=topic, step=k)

    def _paced(self) -> bool:
        return False

    def _raise_fault(self, message: str, topic: str = '', step: int = -1) -> None:
        self.fault = NodeFault(self.fqn, message, topic, step)
        self.get_logger().error(message)
        try:
            self._send_status(NodeStatus.STATE_FAULT, message, topic)
        except Exception:  # noqa: BLE001 - the fault must be reported even if DDS is gone
            pass
        write_fault(self.ctx.run_dir, self.fqn, message, topic, step)
        raise self.fault

    def _write_progress(self, force: bool = False) -> None:
        if self.ctx.run_dir is None:
            return
        now = time.monotonic()
        if not force and now - self._t_progress_file < 0.5:
            return
        self._t_progress_file = now
        d = self.ctx.run_dir / '.run' / 'progress'
        tmp = d / f'.{CK.file_name(self.fqn)}.tmp'
        phase = ('done' if self.done else 'running' if self.started else
                 'gate' if self.ready_sent else 'connecting')
        try:
            if not self._progress_dir_made:
                d.mkdir(parents=True, exist_ok=True)
                self._progress_dir_made = True
            tmp.write_text(json.dumps({'node': self.fqn, 'next_step': self.next_step,
                                       'phase': phase, 'waiting': self._waiting,
                                       'waits': [[t, int(k)] for t, k in self._waits],
                                       'n_steps': self.ctx.clock.n_steps, 'done': self.done,
                                       'started': self.started, 'pid': os.getpid(),
                                       'wall_started': self.wall_started,
                                       'wall_done': self.wall_done,
                                       'closed': self.closed}))
            os.replace(tmp, d / f'{CK.file_name(self.fqn)}.json')
        except OSError:           # a full disk: the launcher's view lags, the run goes on
            try:                  # (its shard says what failed); no 0-byte file is left
                tmp.unlink()
            except OSError:
                pass

    def close(self, reason: str = '') -> None:
        """Flush and close the shard (after the executor stopped)."""
        if self.shard:
            extra = {'done': self.done, 'next_step': self.next_step}
            if self.generation and self._rebuild is None:
                # a restarted life that rebuilt: its shard continues the earlier ones' (one
                # stopped mid-rebuild does not: the earlier shards then count as cut)
                extra['generation'] = self.generation
                extra['continues'] = [p.name for p in CK.node_shards(self.ctx.run_dir, self.fqn)
                                      if CK.shard_key(p)[1] < self.generation]
            if reason:
                extra['stopped'] = reason
            self.shard.close(extra)
            self.shard = None
        self.closed = True
        if self.done:
            self._write_progress(force=True)



def write_fault(run_dir: Path | None, node: str, message: str, topic: str = '',
                step: int = -1) -> None:
    if run_dir is None:
        return
    d = Path(run_dir) / '.run' / 'faults'
    d.mkdir(parents=True, exist_ok=True)
    tmp = d / f'.{CK.file_name(node)}.tmp'
    tmp.write_text(json.dumps({'node': node, 'message': message, 'topic': topic, 'step': step,
                               'wall_time': time.time()}))
    os.replace(tmp, d / f'{CK.file_name(node)}.json')
