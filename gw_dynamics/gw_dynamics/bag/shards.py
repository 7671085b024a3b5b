"""Bags: MCAP shards written inside the publishing processes, merged into a rosbag2 bag.

Recording design (docs/architecture.md, "Recording"): every node writes the CDR bytes it
publishes, at the moment it publishes them, into its own MCAP *shard*
(``RUN/.shards/<node>.mcap``). Nothing crosses a process boundary to be recorded, so nothing
can be dropped by a slow recorder, whatever the rate. At the end of a run (also after a
failure, and by ``scripts/bag_recover.sh`` after a crash) the shards are merged into one
rosbag2 directory ``RUN/bag/`` (``metadata.yaml`` + ``bag_0.mcap``) in the layout
rosbag2_storage_mcap writes: profile ``ros2``, one ``ros2msg`` schema per type with the
full definition, ``cdr`` channels with ``offered_qos_profiles`` and ``topic_type_hash``
metadata, a ``rosbag2`` metadata record, zstd chunks, message indexes and a summary with
statistics.

Log and publish times are simulated nanoseconds. Each shard is written in log-time order,
topics in name order at equal times (the writer holds back messages until its node
declares, with :meth:`ShardWriter.advance`, that nothing earlier will follow), so the merge is a streaming k-way merge with the key
(log_time, node name, position in the shard): the same run gives the same bag bytes in any
process layout.
"""
from __future__ import annotations

import errno
import heapq
import json
import os
import shutil
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import yaml
from mcap.records import Channel, Metadata, Schema

from gw_dynamics.bag.mcapio import McapWriter, Msg, ReadReport, iter_records
from gw_dynamics.bag.msgdefs import MsgRegistry, full_type
from gw_dynamics.framework.checkpoint import shard_key
from gw_dynamics.framework.outdir import OutputWriteError, as_write_error, fsync_dir
from gw_dynamics.framework.process import UNINTERRUPTED

BAG_FILE = 'bag_0.mcap'
SHARD_META = 'gw_shard'
ROS_DISTRO = 'jazzy'
_INFINITE = {'sec': 9223372036, 'nsec': 854775807}
_ZERO = {'sec': 0, 'nsec': 0}


def qos_profile(reliability='reliable', history='keep_all', depth=0, durability='volatile'):
    """One entry of ``offered_qos_profiles`` (rosbag2 metadata version 9 form)."""
    return {'history': history, 'depth': depth, 'reliability': reliability,
            'durability': durability, 'deadline': dict(_INFINITE), 'lifespan': dict(_INFINITE),
            'liveliness': 'automatic', 'liveliness_lease_duration': dict(_INFINITE),
            'avoid_ros_namespace_conventions': False}


@dataclass
class TopicInfo:
    name: str
    type: str                       # 'pkg/msg/Type'
    qos: list = field(default_factory=lambda: [qos_profile()])


# a shard reaches the disk (the OS) at least this often: what a hard kill of its process costs
FLUSH_SIM_NS = 1_000_000_000
FLUSH_WALL_S = 1.0


class ShardWriter:
    """MCAP shard of one node's publications."""

    def __init__(self, path: str | Path, node: str, registry: MsgRegistry | None = None,
                 flush_bytes: int = 64 * 1024, flush_sim_ns: int = FLUSH_SIM_NS,
                 flush_wall_s: float = FLUSH_WALL_S, base_counts: dict[str, int] | None = None):
        """``base_counts``: messages per topic an earlier life of the node published (a
        restarted node's shard declares the node's totals)."""
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.node = node
        self.reg = registry or MsgRegistry()
        # unchunked: messages go straight to the data section, handed to the OS every
        # flush_bytes and at least every flush_sim_ns of simulated time and every
        # flush_wall_s of wall time (the first bound that comes), so a killed writer leaves
        # all but its last <= 1 s (simulated or wall) readable, whatever the load
        self._w = McapWriter(self.path, chunked=False, flush_bytes=flush_bytes,
                             library='gw-pointing shard')
        self.flush_sim_ns = int(flush_sim_ns)
        self.flush_wall_s = float(flush_wall_s)
        self._flushed_sim_ns = 0
        self._flushed_wall = time.monotonic()
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._seq: dict[str, int] = {}
        self.counts: dict[str, int] = {}
        self._base_counts = dict(base_counts or {})
        self._pending: list = []      # heap of (log_time, topic, order, channel_id, data, seq)
        self._order = 0
        self._watermark = -1
        self._closed = False

    def add_topic(self, topic: str, typename: str, qos: list | None = None) -> None:
        t = full_type(typename)
        if topic in self._channels:
            return
        if t not in self._schemas:
            self._schemas[t] = self._w.add_schema(t, 'ros2msg', self.reg.schema_text(t).encode())
        meta = {'offered_qos_profiles': yaml.safe_dump(qos or [qos_profile()], sort_keys=False),
                'topic_type_hash': self.reg.type_hash(t)}
        self._channels[topic] = self._w.add_channel(topic, 'cdr', self._schemas[t], meta)
        self._seq[topic] = 0
        self.counts[topic] = self._base_counts.get(topic, 0)

    def count_only(self, topic: str) -> None:
        """A message the node published that an earlier life's shard already holds (a
        restarted node's rebuild): counted in the totals, not written again."""
        self.counts[topic] += 1

    def write(self, topic: str, log_time_ns: int, data: bytes) -> None:
        if self._w.failed is not None:
            # the disk filled (or another write error): the shard keeps what it has, a
            # readable prefix; nothing more is written to it
            raise self._w.failed
        if self._closed:
            raise RuntimeError(f'shard of {self.node} is closed')
        cid = self._channels[topic]
        self._seq[topic] += 1
        self.counts[topic] += 1
        if log_time_ns <= self._watermark:
            if log_time_ns < self._watermark:
                raise ValueError(f'{self.node}: message on {topic} at {log_time_ns} ns is '
                                 f'earlier than the declared watermark {self._watermark} ns')
        # at equal times, by topic (then in publication order): a streaming node (the link
        # delay) publishes its topics in the order its inputs arrive, the shard does not
        heapq.heappush(self._pending, (log_time_ns, topic, self._order, cid, data,
                                       self._seq[topic]))
        self._order += 1

    @property
    def watermark_ns(self) -> int:
        return max(self._watermark, 0)

    def advance(self, watermark_ns: int) -> None:
        """Declare that no later write will have log_time < ``watermark_ns``; writes what can
        be written: every message up to the watermark. (A node that may still publish at its
        watermark's time on a topic that sorts first, the link delay, declares a watermark
        1 ns before it.)"""
        with UNINTERRUPTED:
            self._watermark = wm = max(self._watermark, watermark_ns)
            p = self._pending
            w = self._w
            while p and p[0][0] <= wm:
                t, _, _, cid, data, seq = heapq.heappop(p)
                w.add_message(cid, t, data, t, seq)
            now = time.monotonic()
            if self._watermark - self._flushed_sim_ns >= self.flush_sim_ns or \
                    now - self._flushed_wall >= self.flush_wall_s:
                w.flush()
                self._flushed_sim_ns, self._flushed_wall = self._watermark, now

    def flush(self, watermark_ns: int | None = None) -> None:
        """:meth:`advance` to ``watermark_ns`` (default: where it is) and hand every message
        up to it to the OS now (a checkpoint, a restarted node reading this shard): a killed
        process loses none of them."""
        with UNINTERRUPTED:
            self.advance(self._watermark if watermark_ns is None else watermark_ns)
            self._w.flush()
        self._flushed_sim_ns, self._flushed_wall = self._watermark, time.monotonic()

    def close(self, extra: dict | None = None) -> None:
        if self._closed:
            return
        if self._w.failed is not None:
            self.abandon()
            raise self._w.failed
        with UNINTERRUPTED:
            self.advance(2**63 - 1)
            info = {'node': self.node, 'published': self.counts}
            if extra:
                info.update(extra)
            self._w.add_metadata(SHARD_META, {'json': json.dumps(info, sort_keys=True)})
            self._w.close()
            self._closed = True

    def abandon(self) -> None:
        """Stop writing as a killed process would (tests of crash recovery)."""
        self._w.abandon()
        self._closed = True


# ---------------------------------------------------------------------------- reading
@dataclass
class ShardContents:
    path: Path
    node: str | None = None
    published: dict[str, int] | None = None
    truncated: bool = False
    error: str = ''
    topics: set = field(default_factory=set)
    continues: list[str] = field(default_factory=list)   # earlier lives' shards (file names)
    continued: bool = False        # a later life of its node continues it (see checkpoint)


def iter_mcap_tolerant(path: str | Path, report: ShardContents | None = None,
                       ) -> Iterator[tuple[Schema | None, Channel, Msg]]:
    """(schema, channel, message) of every readable message in file order.

    A file cut short (killed writer, disk full, copy interrupted) yields what precedes the
    damage and sets ``report.truncated``; it never raises for damaged content. A message of a
    channel the file no longer defines (a damaged chunk defined it, the summary is gone) is
    counted in the report's error.
    """
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    rr = ReadReport()
    orphans = 0
    for rec in iter_records(path, rr):
        if isinstance(rec, Msg):
            ch = channels.get(rec.channel_id)
            if ch is not None:
                yield schemas.get(ch.schema_id), ch, rec
            else:
                orphans += 1
        elif isinstance(rec, Channel):
            channels[rec.id] = rec
            if report is not None:
                report.topics.add(rec.topic)
        elif isinstance(rec, Schema):
            schemas[rec.id] = rec
        elif isinstance(rec, Metadata) and rec.name == SHARD_META and report is not None:
            info = json.loads(rec.metadata['json'])
            report.node = info.get('node')
            report.published = info.get('published')
            report.continues = list(info.get('continues', []))
    if orphans:
        rr.truncated = True
        rr.error = '; '.join([e for e in (rr.error,) if e] + [
            f'{orphans} messages of channels it no longer defines are left out'])
    if report is not None and rr.truncated:
        report.truncated = True
        report.error = rr.error


@dataclass
class MergeResult:
    bag_dir: Path
    topics: dict[str, dict]                  # topic -> {type, recorded, published}
    shards: list[ShardContents]
    message_count: int
    start_ns: int
    end_ns: int

    @property
    def truncated(self) -> list[str]:
        """Shards cut short or damaged (a data section that fails its CRC), but for a killed
        node's that its restarted life continues."""
        return [str(s.path) for s in self.shards if s.truncated and not s.continued]

    @property
    def restarted(self) -> list[str]:
        """The shards of node lives that ended in a kill and were continued."""
        return [str(s.path) for s in self.shards if s.continued]


PARTIAL_PREFIX = '.partial-'       # RUN/.bag.partial-XXXX: a merge in progress (or killed)


def partial_bag_dirs(bag_dir: str | Path) -> list[Path]:
    """The temporary directories unfinished merges into ``bag_dir`` left (killed merges)."""
    bag_dir = Path(bag_dir)
    return sorted(bag_dir.parent.glob(f'.{bag_dir.name}{PARTIAL_PREFIX}*'))


def merge_shards(shard_paths: list[Path], bag_dir: str | Path, *,
                 custom_data: dict[str, str] | None = None,
                 metadata: dict[str, dict[str, str]] | None = None,
                 chunk_size: int = 1024 * 1024) -> MergeResult:
    """Merge shards into the rosbag2 directory ``bag_dir`` (created; must not exist yet).
    ``metadata`` (name -> string map) is written as MCAP metadata records *before* the
    messages, so a bag cut short still carries it (the run's parameters, for replay).

    The bag is written into a temporary directory beside ``bag_dir``
    (``.<name>.partial-XXXX``), synced, and renamed to ``bag_dir`` once ``bag_0.mcap`` and
    ``metadata.yaml`` are complete: ``bag_dir`` appears whole or not at all. A merge that
    fails (disk full, an I/O error, an interruption) removes its temporary directory, which
    also gives back the space it took, leaves the shards untouched and raises; a write error
    is an OutputWriteError naming the bag and the reason ('no space left on device
    (ENOSPC)')."""
    bag_dir = Path(bag_dir)
    if os.path.lexists(bag_dir):
        raise FileExistsError(errno.EEXIST, 'the bag directory exists already', str(bag_dir))
    shard_paths = sorted(Path(p) for p in shard_paths)
    try:
        bag_dir.parent.mkdir(parents=True, exist_ok=True)
        tmp_dir = Path(tempfile.mkdtemp(dir=bag_dir.parent, prefix=f'.{bag_dir.name}{PARTIAL_PREFIX}'))
        os.chmod(tmp_dir, 0o755)
    except OSError as exc:
        raise as_write_error(exc, bag_dir, 'create the bag directory') from exc
    try:
        try:
            res = _merge_into(shard_paths, tmp_dir, custom_data, metadata, chunk_size)
        except OutputWriteError as exc:
            # name the bag's final place, not the temporary one
            target = bag_dir / exc.path.name if exc.path.parent == tmp_dir else bag_dir
            raise OutputWriteError(target, exc, what=exc.what) from exc
        try:
            os.rename(tmp_dir, bag_dir)
        except OSError as exc:
            raise as_write_error(exc, bag_dir, 'create the bag directory') from exc
    except BaseException:
        shutil.rmtree(tmp_dir, ignore_errors=True)
        raise
    fsync_dir(bag_dir.parent)
    res.bag_dir = bag_dir
    return res


def _merge_into(shard_paths, bag_dir: Path, custom_data, metadata, chunk_size):
    reports = [ShardContents(p) for p in shard_paths]
    streams = []
    for i, (p, rep) in enumerate(zip(shard_paths, reports)):
        # a node's restarted lives (<node>.r<g>.mcap) follow its earlier ones at equal times
        node, life = shard_key(p)

        def gen(p=p, rep=rep, node=node, life=life):
            for pos, (schema, ch, msg) in enumerate(iter_mcap_tolerant(p, rep)):
                yield (msg.log_time, node, life, pos), schema, ch, msg
        streams.append(gen())

    out_path = bag_dir / BAG_FILE
    w = McapWriter(out_path, chunked=True, chunk_size=chunk_size, compression='zstd',
                   flush_bytes=1 << 20)
    try:
        for name, data in (metadata or {}).items():
            w.add_metadata(name, data)
        schema_ids: dict[str, int] = {}
        channel_ids: dict[str, int] = {}
        topics: dict[str, dict] = {}
        seq: dict[str, int] = {}
        start_ns, end_ns, count = None, 0, 0
        merged = heapq.merge(*streams, key=lambda x: x[0])
        for (t, _, _, _), schema, ch, msg in merged:
            topic = ch.topic
            if topic not in channel_ids:
                sname = schema.name if schema else ''
                if sname not in schema_ids:
                    schema_ids[sname] = w.add_schema(sname, schema.encoding if schema else '',
                                                     schema.data if schema else b'')
                channel_ids[topic] = w.add_channel(topic, ch.message_encoding, schema_ids[sname],
                                                   dict(ch.metadata))
                topics[topic] = {'type': sname, 'recorded': 0,
                                 'qos': ch.metadata.get('offered_qos_profiles', ''),
                                 'hash': ch.metadata.get('topic_type_hash', '')}
                seq[topic] = 0
            seq[topic] += 1
            topics[topic]['recorded'] += 1
            w.add_message(channel_ids[topic], t, msg.data, msg.publish_time, seq[topic])
            count += 1
            start_ns = t if start_ns is None else start_ns
            end_ns = t
        start_ns = start_ns or 0
        # Published counts, from the shards that were closed properly; a shard whose writer
        # was killed has no count, so its topics' published totals are marked incomplete,
        # unless the node's restarted life continued it (its shard declares the node's totals)
        for topic in topics:
            topics[topic]['published'] = 0
            topics[topic]['published_complete'] = True
        names = {rep.path.name: rep for rep in reports}
        for rep in reports:
            for name in rep.continues:
                if name in names:
                    names[name].continued = True
        for rep in reports:
            if rep.continued:
                continue
            for topic in rep.topics:
                topics.setdefault(topic, {'type': '', 'recorded': 0, 'qos': '', 'hash': '',
                                          'published': 0, 'published_complete': True})
                if rep.published is None:
                    topics[topic]['published_complete'] = False
                else:
                    topics[topic]['published'] += rep.published.get(topic, 0)
        meta = _bag_metadata(topics, count, start_ns, end_ns, custom_data or {})
        w.add_metadata('rosbag2', {'serialized_metadata': yaml.safe_dump(meta, sort_keys=False)})
        w.close(fsync=True)
    except BaseException:
        w.abandon()
        raise
    meta_path = bag_dir / 'metadata.yaml'
    data = yaml.safe_dump(meta, sort_keys=False).encode()
    try:
        fd = os.open(meta_path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        try:
            view = memoryview(data)
            while view:
                view = view[os.write(fd, view):]
            os.fsync(fd)
        finally:
            os.close(fd)
    except OSError as exc:
        raise as_write_error(exc, meta_path) from exc
    fsync_dir(bag_dir)
    for info in topics.values():
        info.pop('qos', None)
        info.pop('hash', None)
    return MergeResult(bag_dir, topics, reports, count, start_ns, end_ns)


def _bag_metadata(topics, count, start_ns, end_ns, custom_data) -> dict:
    duration = end_ns - start_ns if count else 0
    twmc = []
    for name in sorted(topics):
        info = topics[name]
        if not info['recorded']:
            continue
        twmc.append({
            'topic_metadata': {
                'name': name, 'type': info['type'], 'serialization_format': 'cdr',
                'offered_qos_profiles': yaml.safe_load(info['qos']) if info['qos'] else [],
                'type_description_hash': info['hash']},
            'message_count': info['recorded']})
    return {'rosbag2_bagfile_information': {
        'version': 9,
        'storage_identifier': 'mcap',
        'duration': {'nanoseconds': duration},
        'starting_time': {'nanoseconds_since_epoch': start_ns},
        'message_count': count,
        'topics_with_message_count': twmc,
        'compression_format': '',
        'compression_mode': '',
        'relative_file_paths': [BAG_FILE],
        'files': [{'path': BAG_FILE,
                   'starting_time': {'nanoseconds_since_epoch': start_ns},
                   'duration': {'nanoseconds': duration},
                   'message_count': count}],
        'custom_data': {str(k): str(v) for k, v in custom_data.items()},
        'ros_distro': ROS_DISTRO,
    }}


def read_bag(path: str | Path, topics: set[str] | None = None,
             report: ShardContents | None = None) -> Iterator[tuple[str, int, bytes]]:
    """(topic, log_time_ns, cdr bytes) of a bag directory or ``.mcap`` file, in file order
    (log-time order for bags written here). Truncated files yield their readable prefix."""
    path = Path(path)
    if path.is_dir():
        path = path / BAG_FILE
    for _, ch, msg in iter_mcap_tolerant(path, report):
        if topics is None or ch.topic in topics:
            yield ch.topic, msg.log_time, msg.data


def bag_health(path: str | Path, step_ns: int, per_step_topics: list[str]) -> dict:
    """What a bag (possibly damaged: cut, overwritten, a file missing) really holds: its
    readable messages against the count its metadata.yaml declares, whether its file is cut
    or unreadable (and why), and the steps complete on every per-step topic (all steps 0..k-1
    present in order). ``complete`` is True only for an intact bag of every declared message.
    """
    path = Path(path)
    bag_dir = path if path.is_dir() else path.parent
    expected = None
    try:
        info = yaml.safe_load((bag_dir / 'metadata.yaml').read_text())
        expected = int(info['rosbag2_bagfile_information']['message_count'])
    except (OSError, ValueError, TypeError, KeyError, yaml.YAMLError):
        pass
    rep = ShardContents(path)
    count = 0
    nxt = {t: 0 for t in per_step_topics}
    error = ''
    try:
        for topic, log_ns, _ in read_bag(path, None, rep):
            count += 1
            if topic in nxt and log_ns == nxt[topic] * step_ns:
                nxt[topic] += 1
    except OSError as exc:
        rep.truncated, error = True, f'cannot read it: {exc}'
    missing = sorted(t for t in per_step_topics if t not in rep.topics)
    steps = min(nxt.values()) if nxt else 0
    problems = []
    if rep.truncated:
        problems.append(error or rep.error or 'cut short')
    if expected is None:
        problems.append('its metadata.yaml is missing or unreadable')
    elif count != expected:
        problems.append(f'{count} readable messages of the {expected} its metadata.yaml declares')
    if missing:
        problems.append(f'no {", ".join(missing[:4])}' + (' ...' if len(missing) > 4 else ''))
    return {'bag': str(bag_dir), 'complete': not problems, 'problems': problems,
            'messages_readable': count, 'messages_declared': expected,
            'truncated': rep.truncated, 'complete_steps': steps,
            'readable_s': steps * step_ns / 1e9}


PARAMS_META = 'gw_pointing.params'


def params_metadata(files: list[Path]) -> dict[str, str]:
    """The MCAP metadata record that carries a run's parameter files (in load order)."""
    out = {'count': str(len(files))}
    for i, f in enumerate(files):
        out[f'{i}.path'] = str(f)
        out[f'{i}.text'] = Path(f).read_text()
    return out


def read_metadata(path: str | Path, name: str) -> dict[str, str] | None:
    """The first MCAP metadata record called ``name`` of a bag (None if it has none)."""
    path = Path(path)
    if path.is_dir():
        path = path / BAG_FILE
    for rec in iter_records(path, ReadReport()):
        if isinstance(rec, Metadata) and rec.name == name:
            return dict(rec.metadata)
    return None


class BagMetadataError(ValueError):
    """A bag's metadata.yaml that is not rosbag2 metadata."""


def _bag_info(meta: Path) -> list[dict]:
    """The topics_with_message_count of a bag's metadata.yaml; ValueError naming the file
    when it is not rosbag2 metadata (bad YAML, another shape)."""
    try:
        info = yaml.safe_load(meta.read_text())['rosbag2_bagfile_information']
        topics = info['topics_with_message_count']
        for t in topics:
            t['topic_metadata']['name'], t['topic_metadata']['type']
        return topics
    except (yaml.YAMLError, KeyError, TypeError, UnicodeDecodeError) as exc:
        why = str(getattr(exc, 'problem', None) or exc).strip() or type(exc).__name__
        raise BagMetadataError(f'{meta} is not a rosbag2 metadata file ({type(exc).__name__}: '
                         f'{why}); without it the bag\'s own channels are read: move it '
                         'aside, or rebuild it with scripts/bag_recover.sh --force') from None


# what every spacecraft publishes once a step: a step is whole in a bag when it holds them all
PER_STEP = ('plant/truth', 'sensors/frame', 'navigation/solution', 'dfacs/cmd')


def per_step_topics(spacecraft) -> list[str]:
    """The per-step topics of these spacecraft (:data:`PER_STEP` of each)."""
    return [f'/sc_{s}/{t}' for s in spacecraft for t in PER_STEP]


def complete_steps(bag: Path, step_ns: int, topics: list[str]) -> int:
    """How many steps from step 0 on the bag holds every one of ``topics`` for, in order (a
    topic with no message: 0)."""
    nxt = {t: 0 for t in topics}
    for topic, log_ns, _ in read_bag(bag, set(topics)):
        if log_ns == nxt[topic] * step_ns:
            nxt[topic] += 1
    return min(nxt.values()) if nxt else 0


def bag_custom_data(bag_dir: str | Path) -> dict[str, str]:
    """The ``custom_data`` of a bag directory's metadata.yaml (gw_pointing.scenario, .seed,
    .run_id...): empty without one; BagMetadataError when it is not rosbag2 metadata."""
    meta = Path(bag_dir) / 'metadata.yaml'
    if not meta.is_file():
        return {}
    _bag_info(meta)                                 # rosbag2 metadata, or named
    info = yaml.safe_load(meta.read_text())['rosbag2_bagfile_information']
    custom = info.get('custom_data') or {}
    return {str(k): str(v) for k, v in custom.items()} if isinstance(custom, dict) else {}


def bag_topics(path: str | Path) -> dict[str, tuple[str, list]]:
    """topic -> ('pkg/msg/Type', offered QoS profiles) of a bag: from its metadata.yaml,
    or (a bare ``.mcap`` file) from its MCAP channels."""
    path = Path(path)
    meta = path / 'metadata.yaml' if path.is_dir() else None
    if meta and meta.exists():
        return {t['topic_metadata']['name']: (t['topic_metadata']['type'],
                                              t['topic_metadata'].get('offered_qos_profiles') or None)
                for t in _bag_info(meta)}
    out = {}
    for rec in iter_records(path / BAG_FILE if path.is_dir() else path, ReadReport()):
        if isinstance(rec, Channel) and rec.topic not in out:
            q = rec.metadata.get('offered_qos_profiles', '')
            out[rec.topic] = (rec.schema_id, yaml.safe_load(q) if q else None)
        elif isinstance(rec, Schema):
            out.setdefault('\0schemas', {})[rec.id] = rec.name
    names = out.pop('\0schemas', {})
    return {t: (names.get(sid, ''), q) for t, (sid, q) in out.items()}


def bag_types(path: str | Path) -> dict[str, str]:
    """topic -> 'pkg/msg/Type' from a bag's metadata.yaml (or its MCAP channels)."""
    path = Path(path)
    meta = path / 'metadata.yaml' if path.is_dir() else None
    if meta and meta.exists():
        return {t['topic_metadata']['name']: t['topic_metadata']['type']
                for t in _bag_info(meta)}
    out = {}
    for schema, ch, _ in iter_mcap_tolerant(path / BAG_FILE if path.is_dir() else path):
        out.setdefault(ch.topic, schema.name if schema else '')
    return out


__all__ = ['BagMetadataError', 'bag_custom_data', 'complete_steps', 'per_step_topics', 'PER_STEP', 'bag_topics', 'params_metadata', 'read_metadata', 'PARAMS_META', 'ShardWriter', 'merge_shards', 'read_bag', 'iter_mcap_tolerant', 'bag_types',
           'qos_profile', 'BAG_FILE', 'MergeResult', 'ShardContents', 'partial_bag_dirs']
