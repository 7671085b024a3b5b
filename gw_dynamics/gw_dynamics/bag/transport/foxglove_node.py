"""Foxglove bridge: a live Foxglove WebSocket server on a running simulation (``scripts/run.sh
--foxglove [PORT]``), in a process of its own, subscribed over DDS.

Every topic of the graph whose type it knows (discovered once a second, like the recorder)
but the middleware's own (``/rosout``, ``/parameter_events``) is advertised with its ``ros2msg`` schema (the text a bag holds for it) and ``cdr`` encoding,
and its messages are handed to the server as the bytes the nodes published (no
re-encoding), with their simulated time as log time; ``/clock`` is the server's time
(``time`` capability). It subscribes best effort: a reliable publisher never waits for it,
so the run and its bag are those of a run without it; and it subscribes to a topic only while
a viewer watches it (an unwatched topic costs the run nothing). What it streams and drops is counted
(:mod:`gw_dynamics.bag.live`): per topic received, sent, decimated (``--max-rate-hz`` per
topic in wall time; an event topic, published transient local, is sent whole), written to ``--stats FILE`` at the end.

Viewers connect to a relay (:mod:`gw_dynamics.bag.transport.ws_outbox`) on ``--host:--port``
that passes each one on to the SDK's server on a loopback port of its own: a viewer too slow
for what is sent loses the oldest messages of its own outbox (``--backlog`` frames), counted
per viewer and topic (``viewers`` in the stats), never a control frame (one that stops
reading altogether is disconnected once its outbox is full of them); other viewers and the
run do not notice. The SDK's own queue towards the relay is made large enough never to fill
(``client_queue_full``, its notices, stays 0 unless the relay itself falls behind).
"""
from __future__ import annotations

import argparse
import json
import logging
import os
import signal
import sys
import time
from pathlib import Path

from gw_dynamics.bag import live

DEFAULT_BACKLOG = 4096
# the SDK server's queue per connection, the relay's: the relay reads it as it comes, so it
# fills only if the relay's thread is starved for ~a minute of messages
UPSTREAM_BACKLOG = 1 << 16


def parse(argv: list[str]) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog='gw_foxglove')
    ap.add_argument('--port', type=int, default=8765)
    ap.add_argument('--host', default='127.0.0.1')
    ap.add_argument('--topics', default='all', help='comma-separated shell patterns, or all')
    ap.add_argument('--max-rate-hz', type=float, default=live.DEFAULT_RATE_HZ)
    ap.add_argument('--backlog', type=int, default=DEFAULT_BACKLOG,
                    help="frames a viewer's outbox holds (its oldest messages dropped beyond)")
    ap.add_argument('--stats', type=Path, default=None)
    ap.add_argument('--name', default='gw-pointing')
    return ap.parse_args(argv)


class _QueueFull(logging.Handler):
    """Counts the server's 'outbox for client ... full' notices (a slow client's drops)."""

    def __init__(self):
        super().__init__(logging.INFO)
        self.count = 0

    def emit(self, record):
        if 'full' in record.getMessage() and 'client' in record.getMessage():
            self.count += 1


def main(argv: list[str] | None = None) -> int:
    args = parse(sys.argv[1:] if argv is None else argv)
    from gw_dynamics.framework.process import set_parent_death_signal
    set_parent_death_signal()
    import foxglove
    from foxglove import Channel, Schema
    from foxglove.websocket import Capability, ServerListener

    import rclpy
    from rclpy.node import Node
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    from gw_dynamics.bag.codec import codec_for
    from gw_dynamics.bag.msgdefs import MsgRegistry, full_type
    from gw_dynamics.ros.ports_node import msg_class

    # the server's own log lines into this process's log (logs/foxglove.log), and counted
    logging.basicConfig(level=logging.INFO, format='%(asctime)s %(levelname)s %(name)s: %(message)s')
    queue_full = _QueueFull()
    logging.getLogger().addHandler(queue_full)
    foxglove.set_log_level('INFO')
    clients = {'subscriptions': 0}

    class Listener(ServerListener):
        def on_subscribe(self, client, channel) -> None:
            clients['subscriptions'] += 1

    from gw_dynamics.bag.transport.ws_outbox import Outbox
    if args.backlog < 1:
        print(f'gw_foxglove: --backlog must be >= 1, got {args.backlog}', file=sys.stderr)
        return 2
    server = foxglove.start_server(name=args.name, host='127.0.0.1', port=0,
                                   capabilities=[Capability.Time], server_listener=Listener(),
                                   message_backlog_size=UPSTREAM_BACKLOG)
    relay = Outbox(args.host, args.port, server.port, args.backlog)
    try:
        relay.start()
    except OSError as exc:
        server.stop()
        print(f'gw_foxglove: cannot listen on {args.host}:{args.port}: {exc}', file=sys.stderr)
        return 2
    patterns = [p.strip() for p in args.topics.split(',') if p.strip()]
    reg = MsgRegistry()
    # ground-side errors against the truth, per spacecraft (computed only while watched)
    import json as _json
    from gw_dynamics.framework.module import quat
    err_schema = Schema(name='gw_live/AttitudeErrors', encoding='jsonschema',
                        data=_json.dumps(live.ERRORS_SCHEMA).encode())
    derived = {}
    for sc in 'abc':
        topic = live.errors_topic(sc)
        if live.selected(topic, patterns):
            derived[sc] = (Channel(topic, schema=err_schema, message_encoding='json'),
                           live.ErrorPairs(), live.Stream(topic, args.max_rate_hz, stamped=False))
    # the constellation as a 3D scene (computed only while watched)
    scene = None
    if live.selected(live.CONSTELLATION_TOPIC, patterns):
        scene = (Channel(live.CONSTELLATION_TOPIC,
                         schema=Schema(name='foxglove.SceneUpdate', encoding='jsonschema',
                                       data=_json.dumps(live.SCENE_SCHEMA).encode()),
                         message_encoding='json'),
                 live.Constellation(), live.Stream(live.CONSTELLATION_TOPIC, args.max_rate_hz,
                                                   stamped=False))
    decoders = {}
    streams: dict[str, live.Stream] = {}
    channels: dict = {}
    state = {'clock_ns': 0, 'stop': False}
    tick = live.TimeThrottle()
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                     reliability=ReliabilityPolicy.BEST_EFFORT,
                     durability=DurabilityPolicy.VOLATILE)
    # an event topic (its publisher transient local) is read with its history: a viewer that
    # comes late, and the scene's acquisition states, still get the events before
    qos_events = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                            reliability=ReliabilityPolicy.RELIABLE,
                            durability=DurabilityPolicy.TRANSIENT_LOCAL)
    events: set[str] = set()

    def on_signal(signum, frame):
        state['stop'] = True
    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGHUP, on_signal)        # started over ssh: the session's end
    rclpy.init(args=['--ros-args'], signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    node = Node('foxglove_bridge')
    subs = {}

    def derive_scene(data: bytes, topic: str, now: float) -> None:
        chan, const, stream = scene
        if not chan.has_sinks():
            return
        sc = topic.split('/')[1][3:]
        t_ns, _, rec = decoders[topic].decode(data)
        if topic.endswith('/navigation/acquisition'):
            def text(v):
                return bytes(v).rstrip(b'\0').decode(errors='replace')
            const.acquisition(sc, text(rec['link']), int(rec['state']), text(rec['state_name']))
            return
        at = const.truth_at(sc, int(rec['step']), rec['r_i_m'], rec['laser_on'])
        if at is not None and stream.offer(b'', now, t_ns) is not None:
            chan.log(const.encode(const.scene(int(rec['step']), t_ns, at)), log_time=t_ns)

    def derive(data: bytes, topic: str, now: float) -> None:
        parts = topic.split('/')
        if scene is not None and topic.endswith(('/plant/truth', '/navigation/acquisition')):
            derive_scene(data, topic, now)
        if len(parts) < 4 or not parts[1].startswith('sc_') or parts[1][3:] not in derived:
            return
        chan, pairs, stream = derived[parts[1][3:]]
        if not chan.has_sinks():
            return
        what = '/'.join(parts[2:])
        if what not in ('plant/truth', 'sensors/frame', 'navigation/solution'):
            return
        t_ns, _, rec = decoders[topic].decode(data)
        k = int(rec['step'])
        if what == 'plant/truth':
            pairs.truth_at(k, quat(rec['q_bi']))
        elif what == 'sensors/frame':
            st = rec['star_tracker']
            pairs.measured_at(k, quat(st['q_bi_meas']) if st['valid'] else None)
        else:
            e = pairs.estimate_at(k, quat(rec['q_bi_est']) if rec['valid'] else None)
            if e is not None and stream.offer(b'', now, t_ns) is not None:
                chan.log(pairs.encode(e), log_time=t_ns)

    def on_message(data: bytes, topic: str) -> None:
        now = time.monotonic()
        if (derived or scene) and topic in decoders:
            try:
                derive(data, topic, now)
            except Exception as exc:  # noqa: BLE001 - a viewer's extra, never the run's
                node.get_logger().warning(f'a derived view from {topic}: {exc}')
        if topic == live.CLOCK_TOPIC:
            t = live.stamp_ns(data)
            if t is not None:
                state['clock_ns'] = max(state['clock_ns'], t)
                if tick.due(now):
                    server.broadcast_time(state['clock_ns'])
        s = streams.get(topic)
        if s is None:
            return
        t = s.offer(data, now, state['clock_ns'])
        if t is not None:
            channels[topic].log(data, log_time=t)

    def discover() -> None:
        for topic, types in node.get_topic_names_and_types():
            if topic in subs or len(types) != 1:
                continue
            typ = types[0]
            try:
                cls = msg_class(typ)
                schema = reg.schema_text(full_type(typ)).encode()
                stamped = codec_for(typ).has_header or full_type(typ) == 'rosgraph_msgs/msg/Clock'
            except Exception as exc:  # noqa: BLE001 - a type it cannot describe is left out
                node.get_logger().warning(f'not streaming {topic} ({typ}): {exc}')
                subs[topic] = None
                continue
            pubs = node.get_publishers_info_by_topic(topic)
            if not pubs:
                continue                         # look again once it has a publisher
            if topic.endswith(('/plant/truth', '/sensors/frame', '/navigation/solution',
                               '/navigation/acquisition')):
                decoders[topic] = codec_for(typ)
            if scene is not None and topic.endswith('/plant/truth'):
                scene[1].set_spacecraft([*scene[1].sc, topic.split('/')[1][3:]])
            if any(p.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in pubs):
                events.add(topic)
            if live.selected(topic, patterns):
                channels[topic] = Channel(topic, schema=Schema(name=full_type(typ), encoding='ros2msg',
                                                               data=schema),
                                          message_encoding='cdr')
                streams[topic] = live.Stream(topic, args.max_rate_hz, stamped, topic in events)
            elif topic != live.CLOCK_TOPIC and topic not in decoders:
                subs[topic] = None
                continue
            subs[topic] = False                  # known; subscribed while watched (watch)
            classes[topic] = cls
        watch()

    def wanted(topic: str) -> bool:
        """A topic is subscribed only while a viewer watches it (or the errors derived from
        it): an unwatched topic costs the run nothing (a handed-over one stays in its process)."""
        if topic == live.CLOCK_TOPIC:
            return True
        ch = channels.get(topic)
        if ch is not None and ch.has_sinks():
            return True
        parts = topic.split('/')
        if scene is not None and scene[0].has_sinks() and \
                topic.endswith(('/plant/truth', '/navigation/acquisition')):
            return True
        d = derived.get(parts[1][3:]) if topic in decoders and len(parts) > 1 and \
            topic.endswith(('/plant/truth', '/sensors/frame', '/navigation/solution')) else None
        return d is not None and d[0].has_sinks()

    def watch() -> None:
        for topic, sub in list(subs.items()):
            if sub is None:
                continue
            want = wanted(topic)
            if want and sub is False:
                subs[topic] = node.create_subscription(
                    classes[topic], topic, lambda d, t=topic: on_message(d, t),
                    qos_events if topic in events else qos, raw=True)
            elif not want and sub is not False:
                node.destroy_subscription(sub)
                subs[topic] = False
    classes = {}
    node.create_timer(1.0, discover)
    node.create_timer(0.2, watch)
    discover()
    url = f'ws://{args.host}:{relay.port}'
    print(f'gw_foxglove: Foxglove WebSocket server on {url}', flush=True)
    from rclpy.executors import SingleThreadedExecutor
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    try:
        while not state['stop'] and rclpy.ok():
            ex.spin_once(timeout_sec=0.2)
    finally:
        relay.stop()
        server.stop()
        viewers = relay.report()
        stats = {'url': url, 'max_rate_hz': args.max_rate_hz,
                 'backlog_per_client': args.backlog, 'topics': patterns or ['all'],
                 'subscriptions': clients['subscriptions'],
                 'viewers': viewers, 'dropped': viewers['dropped'],
                 'client_queue_full': queue_full.count,
                 'streams': {t: s.report() for t, s in sorted(streams.items())},
                 'derived': {d[2].topic: d[2].report()
                             for d in [*derived.values(), *([scene] if scene else [])]}}
        if args.stats is not None:            # whole or not at all (read as it appears)
            args.stats.parent.mkdir(parents=True, exist_ok=True)
            tmp = args.stats.with_name(args.stats.name + '.tmp')
            tmp.write_text(json.dumps(stats, indent=1) + '\n')
            os.replace(tmp, args.stats)
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
