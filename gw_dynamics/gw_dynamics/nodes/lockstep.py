"""The rclpy layer every gw-pointing node shares (the only place, with the node modules,
that imports rclpy).

A :class:`StepNode` is event driven: it declares per-step *inputs* (topics whose messages
carry the simulated stamp of a step) and *outputs*; the framework keys every arriving
message by its step, and calls :meth:`StepNode.step` once for each step, in order, as soon
as every required input of that step has arrived. Nothing depends on arrival order or wall
time, so a run's data is the same in any process layout and under any load.

Also here: parameters (read from the ``--params-file`` files into nested dicts for the
numeric cores), fast publishing through :mod:`gw_dynamics.codec`, in-process recording into
the node's MCAP shard (:mod:`gw_dynamics.bag`), the start gate (time masters wait until every
node of the run reports READY on ``/gw/status``), the wall-clock watchdog that names the topic
a stalled node waits on, progress files for the launcher, and an orderly shutdown.
"""
from __future__ import annotations

import importlib
import json
import os
import signal
import sys
import time
import traceback
from collections import deque
from pathlib import Path
from typing import Any, Callable

import rclpy
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy)
from rclpy.task import Future

from gw_msgs.msg import NodeStatus

from .. import params as P
from ..bag import ShardWriter, qos_profile
from ..codec import codec_for
from ..module import Module, RunInfo
from ..msgdefs import full_type
from ..simtime import ns_to_s

QOS_STEP = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)
QOS_EVENT = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL)
QOS_STATUS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=20,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)
QOS_STEP_REC = [qos_profile('reliable', 'keep_all', 0, 'volatile')]
QOS_EVENT_REC = [qos_profile('reliable', 'keep_all', 0, 'transient_local')]
QOS_STATUS_REC = [qos_profile('reliable', 'keep_last', 20, 'transient_local')]

STATUS_TOPIC = '/gw/status'
EXIT_FAULT = 3
EXIT_INTERRUPTED = 130


class NodeFault(RuntimeError):
    """A node must stop the run (watchdog, bad configuration, internal error)."""

    def __init__(self, node: str, message: str, topic: str = '', step: int = -1):
        super().__init__(message)
        self.node, self.topic, self.step = node, topic, step


def msg_class(typename: str):
    pkg, _, t = full_type(typename).split('/')
    return getattr(importlib.import_module(f'{pkg}.msg'), t)


RunContext = RunInfo           # the run-wide parameters (gw_dynamics.module.RunInfo)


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
        if node.shard:
            node.shard.add_topic(self.topic, typename, QOS_EVENT_REC if event else QOS_STEP_REC)
        INTRA.outputs.setdefault(self.topic, []).append(self)

    def new(self):
        """A fresh (1,) record array with the definition's defaults; fill ``arr[0][...]``."""
        return self.codec.template(self.frame_id)

    def publish(self, stamp_ns: int, arr) -> bytes:
        data = self.codec.encode(stamp_ns, arr, self.frame_id)
        # on DDS unless every subscriber is in this process (then only for those outside it)
        with UNINTERRUPTED:
            if not self.local or self.observed or self.event:
                self.pub.publish(data)
            if self.node.shard:
                self.node.shard.write(self.topic, stamp_ns, data)
            self.count += 1
        if self.local:
            # the record itself, read-only as a decoded one is (the values the bytes carry)
            arr.flags.writeable = False
            INTRA.deliver(self.local, stamp_ns, arr[0])
        return data


class _Uninterrupted:
    """``with UNINTERRUPTED:`` defers a SIGINT (KeyboardInterrupt) to the end of the block, so
    a message is published and written to the shard both or neither: an interrupted run's
    bag then has every message its nodes published (the shard's published count matches).
    Active once :func:`run_nodes` installed :func:`_on_sigint`."""
    __slots__ = ('depth', 'pending')

    def __init__(self) -> None:
        self.depth = 0
        self.pending = False

    def __enter__(self) -> None:
        self.depth += 1

    def __exit__(self, *exc) -> None:
        self.depth -= 1
        if self.pending and self.depth == 0:
            self.pending = False
            raise KeyboardInterrupt


UNINTERRUPTED = _Uninterrupted()


def _on_sigint(signum, frame) -> None:
    if UNINTERRUPTED.depth:
        UNINTERRUPTED.pending = True
    else:
        raise KeyboardInterrupt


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
    topic echo``, a foreign recorder; looked up on the node's 20 Hz timer), and event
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
        self.shard = None
        if self.ctx.record and self.ctx.run_dir is not None:
            self.shard = ShardWriter(self.ctx.run_dir / '.shards' / f'{_file_name(self.fqn)}.mcap',
                                     self.fqn)
        self.inputs: list[Input] = []
        self.outputs: list[Output] = []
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
        self.wall_done: float | None = None
        self._gate_seen: dict[str, int] = {}
        self._status = EventOutput(self, STATUS_TOPIC, 'gw_msgs/NodeStatus', QOS_STATUS,
                                   QOS_STATUS_REC)
        if self.TIME_MASTER:
            self._gate_sub = self.create_subscription(NodeStatus, STATUS_TOPIC,
                                                      self._on_status, QOS_STATUS)
        self._timer = self.create_timer(0.05, self._on_timer)

    # ------------------------------------------------------------------ declarations
    def add_output(self, topic, typename, **kw) -> Output:
        o = Output(self, topic, typename, **kw)
        self.outputs.append(o)
        return o

    def add_event_output(self, topic, typename) -> EventOutput:
        return EventOutput(self, topic, typename)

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
        if progressed:
            self._progress()

    def _progress(self) -> None:
        self._t_progress = time.monotonic()
        if self.finished() and not self.done:
            self._set_done()
        if self.shard:
            self.shard.advance(self.watermark_ns())

    def _set_done(self) -> None:
        self.done = True
        self.wall_done = time.time()
        if self.on_done is not None:
            self.on_done()
        self._send_status(NodeStatus.STATE_DONE, 'processed the final step')
        self._write_progress(force=True)

    def _send_status(self, state: int, message: str = '', topic: str = '') -> None:
        k_last = max(min(self.next_step, self.ctx.clock.n_steps) - 1, 0)
        stamp = self.ctx.clock.t_ns(k_last)
        if self.shard:
            stamp = max(stamp, self.shard.watermark_ns)
        self._status.publish(stamp, {'node': self.fqn, 'topic': topic, 'message': message},
                             {'state': state, 'step': self.next_step})

    def _on_status(self, msg: NodeStatus) -> None:
        if msg.state == NodeStatus.STATE_READY:
            self._gate_seen[msg.node] = 1

    def _matched(self) -> bool:
        return not self._unmatched()

    def _unmatched(self) -> list[str]:
        out = [f'{o.topic} (no subscriber)' for o in self.outputs
               if o.required and not getattr(o, 'local', None) and o.pub.get_subscription_count() == 0]
        out += [f'{i.topic} (no publisher)' for i in self.inputs
                if not i.local and i.sub.get_publisher_count() == 0]
        return out

    def _on_timer(self) -> None:
        if self.fault or self.done:
            return
        for o in self.outputs:
            if getattr(o, 'local', None):   # handed over in the process: anyone outside?
                o.observed = o.pub.get_subscription_count() > 0
        now = time.monotonic()
        if not self.ready_sent and self._matched():
            self.ready_sent = True
            self._send_status(NodeStatus.STATE_READY, 'connected')
        if not self.started:
            missing = [g for g in self.ctx.start_gate if g not in self._gate_seen]
            if self.ready_sent and not missing:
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
        self._write_progress()
        # until this node has done the run's first step, the wait is the start-up (the other
        # nodes open their start gates at slightly different times and may still be loading
        # their compiled kernels): the start-up timeout applies
        first = self.next_step == 0
        limit = self.ctx.startup_s if first else self.ctx.watchdog_s
        if now - self._t_progress > limit and not self._paced():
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
        if not self._progress_dir_made:
            d.mkdir(parents=True, exist_ok=True)
            self._progress_dir_made = True
        tmp = d / f'.{_file_name(self.fqn)}.tmp'
        tmp.write_text(json.dumps({'node': self.fqn, 'next_step': self.next_step,
                                   'n_steps': self.ctx.clock.n_steps, 'done': self.done,
                                   'started': self.started, 'pid': os.getpid(),
                                   'wall_started': self.wall_started,
                                   'wall_done': self.wall_done,
                                   'closed': self.closed}))
        os.replace(tmp, d / f'{_file_name(self.fqn)}.json')

    def close(self, reason: str = '') -> None:
        """Flush and close the shard (after the executor stopped)."""
        if self.shard:
            extra = {'done': self.done, 'next_step': self.next_step}
            if reason:
                extra['stopped'] = reason
            self.shard.close(extra)
            self.shard = None
        self.closed = True
        if self.done:
            self._write_progress(force=True)


class ModuleNode(StepNode):
    """A node that runs one :class:`gw_dynamics.module.Module`: its ports become the node's
    inputs and outputs; each output record is published stamped with its step's time."""

    MODULE: type[Module]
    NEEDS_SPACECRAFT = True

    def __init__(self, *, cli_args=None):
        self.TIME_MASTER = self.MODULE.TIME_MASTER
        super().__init__(self.MODULE.ROLE, cli_args=cli_args)
        from .common import spacecraft_of
        try:
            sc = spacecraft_of(self) if self.NEEDS_SPACECRAFT else None
            self.module = self.MODULE(self.params, sc, self.ctx)
        except (P.ConfigError, ValueError, KeyError) as exc:
            raise NodeFault(self.fqn, f'bad parameters: {exc}') from None
        try:
            self.module.prepare()
        except Exception as exc:  # noqa: BLE001 - named, not a parameter error
            raise NodeFault(self.fqn, f'could not prepare the {self.MODULE.ROLE} module '
                            f'(compiled kernels, models): {type(exc).__name__}: {exc}') from None
        for port in self.MODULE.INPUTS:
            self.add_input(port.topic, port.type, name=port.name, offset=port.offset)
        self.outs = {port.name: self.add_output(port.topic, port.type, frame_id=port.frame_id,
                                                event=port.event)
                     for port in self.MODULE.OUTPUTS}
        self._t_wall0 = None

    def begin(self) -> None:
        self._t_wall0 = time.monotonic()
        self._emit(self.module.begin())

    def step(self, k: int, msgs: dict) -> None:
        if self.ctx.null_modules:
            self._emit(self.module.null_step(k))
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
                        time.sleep(wait)          # pacing only: the data do not depend on it
                self.outs[name].publish(self.ctx.clock.t_ns(k), arr)


def _file_name(fqn: str) -> str:
    return fqn.strip('/').replace('/', '__') or 'root'


def write_fault(run_dir: Path | None, node: str, message: str, topic: str = '',
                step: int = -1) -> None:
    if run_dir is None:
        return
    d = Path(run_dir) / '.run' / 'faults'
    d.mkdir(parents=True, exist_ok=True)
    tmp = d / f'.{_file_name(node)}.tmp'
    tmp.write_text(json.dumps({'node': node, 'message': message, 'topic': topic, 'step': step,
                               'wall_time': time.time()}))
    os.replace(tmp, d / f'{_file_name(node)}.json')


def _run_dir_from_args(argv: list[str], fqn: str) -> Path | None:
    """run.dir from the --params-file files of a command line (for faults raised while a
    node was being built)."""
    files = [argv[i + 1] for i, a in enumerate(argv[:-1]) if a == '--params-file']
    try:
        d = P.get_str(P.load_node_params(files, fqn), 'run.dir', '')
    except (P.ConfigError, OSError):
        return None
    return Path(d) if d else None


def _profiler():
    """CPU-time profile of the spin loop when GW_PROFILE_DIR is set (development aid)."""
    if not os.environ.get('GW_PROFILE_DIR'):
        return None
    import cProfile
    p = cProfile.Profile(time.process_time)
    p.enable()
    return p


def _set_parent_death_signal() -> None:
    """Ask Linux to SIGTERM this process when its parent (the launcher) dies."""
    try:
        import ctypes
        libc = ctypes.CDLL('libc.so.6', use_errno=True)
        libc.prctl(1, signal.SIGTERM)       # PR_SET_PDEATHSIG
    except OSError:
        pass


def run_nodes(factories: list[Callable[[], Node]], *, args: list[str] | None = None,
              intra_process: bool = False) -> int:
    """Create the nodes, spin them on one EventsExecutor until every StepNode is done, a fault
    is raised or the process is interrupted; then close shards and shut down in the order
    that avoids Fast DDS spinning at exit. Returns the process exit code."""
    _set_parent_death_signal()
    INTRA.__init__()                        # this run's nodes register anew
    # before rclpy.init, whose handler chains to this one: SIGINT still stops the executor,
    # but never between publishing a message and recording it
    signal.signal(signal.SIGINT, _on_sigint)
    rclpy.init(args=args if args is not None else sys.argv)
    from rclpy.experimental import EventsExecutor
    executor = EventsExecutor()
    nodes: list[Node] = []
    code = 0
    reason = ''
    try:
        for f in factories:
            n = f()
            nodes.append(n)
            executor.add_node(n)
        steppers = [n for n in nodes if isinstance(n, StepNode)]
        if intra_process and steppers and all(n.ctx.intra_process for n in steppers):
            INTRA.link(executor)
        # the executor spins in C++ until every node is done (a future each node's last step
        # completes), instead of returning to Python after every event
        all_done = Future()

        def check_done() -> None:
            if all(n.done for n in steppers) and not all_done.done():
                all_done.set_result(True)
        for n in steppers:
            n.on_done = check_done
        prof = _profiler()
        try:
            check_done()
            while not all_done.done():
                # bounded waits: without a timeout this call hung every process of a run,
                # busy (tried once: a smoke run never ended)
                executor.spin_until_future_complete(all_done, timeout_sec=1.0)
                if not all_done.done() and not rclpy.ok():
                    raise ExternalShutdownException()
        finally:
            if prof is not None:
                prof.disable()
                prof.dump_stats(os.environ['GW_PROFILE_DIR'] + f'/{os.getpid()}.prof')
        for n in nodes:                     # deliver the last messages before leaving
            for p in getattr(n, 'outputs', []):
                p.pub.wait_for_all_acked(Duration(seconds=10.0))
    except NodeFault as exc:
        code, reason = EXIT_FAULT, str(exc)
        print(f'FAULT {exc.node}: {exc}', file=sys.stderr, flush=True)
        if not any(getattr(n, 'fault', None) is exc for n in nodes):   # raised in a constructor
            argv = getattr(exc, 'argv', None) or (args if args is not None else sys.argv)
            write_fault(_run_dir_from_args(argv, exc.node), exc.node, str(exc), exc.topic, exc.step)
    except (KeyboardInterrupt, ExternalShutdownException):
        code, reason = EXIT_INTERRUPTED, 'interrupted'
    finally:
        for n in nodes:
            if isinstance(n, StepNode):
                try:
                    n.close(reason)
                except Exception as exc:  # noqa: BLE001
                    print(f'could not close the shard of {n.fqn}: {exc}', file=sys.stderr)
        executor.shutdown()
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown()
    return code


def main_for(node_cls) -> Callable[[], None]:
    """Console-script entry point for one node class."""
    def main() -> None:
        sys.exit(run_nodes([lambda: node_cls()]))
    return main
