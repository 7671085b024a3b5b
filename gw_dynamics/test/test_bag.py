"""Shards, merge into a rosbag2 bag, truncation recovery; readable by rosbags, mcap and
mcap-ros2-support."""

import pytest
import yaml
from mcap.reader import make_reader

from gw_dynamics.bag.codec import codec_for
from gw_dynamics.bag.shards import ShardWriter, merge_shards, read_bag

TYPE = 'gw_msgs/msg/MosaAngle'


def msg(k, value):
    c = codec_for(TYPE)
    arr = c.template()
    arr[0]['step'] = k
    arr[0]['alpha_mosa2_rad'] = value
    arr[0]['valid'] = True
    return c.encode(k * 100_000_000, arr)


def make_shards(d, n=200):
    a = ShardWriter(d / 'sc_a__sensors.mcap', '/sc_a/sensors', flush_bytes=4096)
    b = ShardWriter(d / 'link_delay.mcap', '/link_delay', flush_bytes=4096)
    a.add_topic('/sc_a/sensors/mosa_angle', TYPE)
    b.add_topic('/sc_a/link/x', TYPE)
    b.add_topic('/sc_b/link/x', TYPE)
    for k in range(n):
        a.write('/sc_a/sensors/mosa_angle', k * 100_000_000, msg(k, k * 1.0))
        a.advance(k * 100_000_000)
        # b writes two topics out of order (one 5 steps ahead): the shard reorders
        b.write('/sc_a/link/x', (k + 5) * 100_000_000, msg(k + 5, -k))
        b.write('/sc_b/link/x', k * 100_000_000, msg(k, 2.0 * k))
        b.advance(k * 100_000_000)
    return a, b


def test_merge_is_ordered_complete_and_readable(tmp_path):
    a, b = make_shards(tmp_path)
    a.close()
    b.close()
    res = merge_shards(sorted(tmp_path.glob('*.mcap')), tmp_path / 'bag')
    assert res.message_count == 600 and not res.truncated
    assert res.topics['/sc_a/sensors/mosa_angle'] == {'type': TYPE, 'recorded': 200,
                                                      'published': 200, 'published_complete': True}
    times = [t for _, t, _ in read_bag(tmp_path / 'bag')]
    assert times == sorted(times)
    meta = yaml.safe_load((tmp_path / 'bag' / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['message_count'] == 600 and meta['storage_identifier'] == 'mcap'
    # the official mcap reader: summary, statistics, schemas
    with open(tmp_path / 'bag' / 'bag_0.mcap', 'rb') as f:
        r = make_reader(f)
        s = r.get_summary()
        assert s.statistics.message_count == 600
        assert {sc.name for sc in s.schemas.values()} == {TYPE}
        assert all(sc.encoding == 'ros2msg' for sc in s.schemas.values())
        assert 'MSG: std_msgs/Header' in next(iter(s.schemas.values())).data.decode()
        assert all('topic_type_hash' in ch.metadata for ch in s.channels.values())
        assert any(m.name == 'rosbag2' for m in r.iter_metadata())
    # rosbags: opens the directory, decodes with the stored definitions
    from rosbags.highlevel import AnyReader
    with AnyReader([tmp_path / 'bag']) as rd:
        vals = [rd.deserialize(raw, c.msgtype).alpha_mosa2_rad
                for c, _, raw in rd.messages() if c.topic == '/sc_b/link/x']
    assert vals == [2.0 * k for k in range(200)]
    # mcap-ros2-support: the mcap library's own ROS 2 decoder, from the schemas in the file
    from mcap_ros2.decoder import DecoderFactory
    with open(tmp_path / 'bag' / 'bag_0.mcap', 'rb') as f:
        r = make_reader(f, decoder_factories=[DecoderFactory()])
        got = [(ch.topic, m.log_time, d.step, d.alpha_mosa2_rad, d.header.stamp.sec,
                d.header.stamp.nanosec)
               for _, ch, m, d in r.iter_decoded_messages(topics=['/sc_a/link/x'])]
    assert got == [('/sc_a/link/x', k * 100_000_000, k, -(k - 5.0), (k * 100_000_000) // 10**9,
                    (k * 100_000_000) % 10**9) for k in range(5, 205)]


def test_every_file_carries_its_data_sections_crc_and_a_changed_byte_is_said(tmp_path):
    """Shards and the bag carry their data section's CRC-32 in Data End, as MCAP defines it
    (the mcap library's reader validates it); a byte changed in a closed shard after it was
    written (its messages unchunked: nothing else would see it) is said, every message still
    read, and the merge counts that shard as damaged, not as complete."""
    from mcap.records import DataEnd
    from mcap.stream_reader import StreamReader

    from gw_dynamics.bag.mcapio import Msg, ReadReport, iter_records
    a, b = make_shards(tmp_path, n=100)
    a.close()
    b.close()
    merge_shards(sorted(tmp_path.glob('*.mcap')), tmp_path / 'bag')
    for f in (tmp_path / 'sc_a__sensors.mcap', tmp_path / 'bag' / 'bag_0.mcap'):
        # the library's stream reader checks the CRC (CRCValidationError when it fails)
        ends = [r for r in StreamReader(str(f), validate_crcs=True).records
                if isinstance(r, DataEnd)]
        assert len(ends) == 1 and ends[0].data_section_crc != 0, f
        rep = ReadReport()
        assert sum(isinstance(m, Msg) for m in iter_records(f, rep)) in (100, 300)
        assert not rep.truncated and not rep.crc_mismatch, rep
    shard = tmp_path / 'sc_a__sensors.mcap'
    data = bytearray(shard.read_bytes())
    i = data.rfind(msg(50, 50.0)[-16:])       # a byte inside message 50's payload
    assert i > 0
    data[i] ^= 0x01
    shard.write_bytes(bytes(data))
    rep = ReadReport()
    assert sum(isinstance(m, Msg) for m in iter_records(shard, rep)) == 100
    assert rep.truncated and rep.crc_mismatch
    assert rep.error.startswith('its data section does not match its CRC: a byte changed')
    res = merge_shards(sorted(tmp_path.glob('*.mcap')), tmp_path / 'bag2')
    assert res.truncated == [str(shard)]


def test_same_input_gives_identical_bag_bytes(tmp_path):
    for d in ('x', 'y'):
        (tmp_path / d).mkdir()
        a, b = make_shards(tmp_path / d)
        a.close()
        b.close()
        merge_shards(sorted((tmp_path / d).glob('*.mcap')), tmp_path / d / 'bag')
    assert (tmp_path / 'x/bag/bag_0.mcap').read_bytes() == (tmp_path / 'y/bag/bag_0.mcap').read_bytes()


def test_killed_writer_leaves_a_recoverable_prefix(tmp_path):
    a, b = make_shards(tmp_path, n=400)
    a.close()
    # b is never closed (its process was SIGKILLed): only complete chunks reached the file
    b.abandon()
    res = merge_shards(sorted(tmp_path.glob('*.mcap')), tmp_path / 'bag')
    assert res.truncated == [str(tmp_path / 'link_delay.mcap')]
    t = res.topics['/sc_b/link/x']
    assert 0 < t['recorded'] < 400 and t['published_complete'] is False
    assert res.topics['/sc_a/sensors/mosa_angle']['recorded'] == 400
    # the recovered messages are an exact prefix
    vals = [codec_for(TYPE).decode(d)[2]['alpha_mosa2_rad'] for tp, _, d in read_bag(tmp_path / 'bag')
            if tp == '/sc_b/link/x']
    assert vals == [2.0 * k for k in range(len(vals))]


def test_truncated_bag_reads_its_prefix(tmp_path):
    a, b = make_shards(tmp_path, n=2000)
    a.close()
    b.close()
    merge_shards(sorted(tmp_path.glob('*.mcap')), tmp_path / 'bag', chunk_size=8192)
    data = (tmp_path / 'bag' / 'bag_0.mcap').read_bytes()
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes(data[: len(data) // 2])
    from gw_dynamics.bag.shards import ShardContents
    rep = ShardContents(cut)
    n = sum(1 for _ in read_bag(cut, report=rep))
    assert rep.truncated and 0 < n < 6000


def test_watermark_violation_is_an_error(tmp_path):
    w = ShardWriter(tmp_path / 's.mcap', '/n')
    w.add_topic('/t', TYPE)
    w.write('/t', 500, msg(0, 0.0))
    w.advance(1000)
    with pytest.raises(ValueError, match='earlier than the declared watermark'):
        w.write('/t', 900, msg(0, 0.0))


def _recovered_steps(tmp_path, shard) -> list[int]:
    res = merge_shards([shard], tmp_path / 'bag')
    assert res.truncated == [str(shard)]
    return [codec_for(TYPE).decode(d)[2]['step'] for _, _, d in read_bag(tmp_path / 'bag')]


def test_a_hard_kill_costs_at_most_a_second_of_simulated_time(tmp_path, monkeypatch):
    """A small per-step topic never fills the byte buffer in a run's span, yet a writer killed
    at any step has every message older than one simulated second on disk, on a machine of
    any speed (the wall clock stands still here)."""
    import gw_dynamics.bag.shards as S
    monkeypatch.setattr(S.time, 'monotonic', lambda: 1000.0)
    shard = tmp_path / 'nav.mcap'
    w = ShardWriter(shard, '/sc_a/navigation')            # the default 64 kB buffer
    w.add_topic('/sc_a/navigation/x', TYPE)
    for k in range(157):                                    # killed after step 156 (15.6 s)
        w.write('/sc_a/navigation/x', k * 100_000_000, msg(k, 0.0))
        w.advance(k * 100_000_000)
    w.abandon()
    steps = _recovered_steps(tmp_path, shard)
    assert steps == list(range(len(steps))) and steps[-1] >= 156 - 10


def test_a_hard_kill_costs_at_most_a_second_of_wall_time(tmp_path, monkeypatch):
    """A run slower than real time (paced, or a loaded host) is bounded by the wall clock."""
    import gw_dynamics.bag.shards as S
    clock = [0.0]
    monkeypatch.setattr(S.time, 'monotonic', lambda: clock[0])
    shard = tmp_path / 'nav.mcap'
    w = ShardWriter(shard, '/sc_a/navigation', flush_sim_ns=10**15)   # no simulated bound
    w.add_topic('/sc_a/navigation/x', TYPE)
    for k in range(40):
        clock[0] = 0.25 * k                                  # 4 steps a wall second
        w.write('/sc_a/navigation/x', k * 100_000_000, msg(k, 0.0))
        w.advance(k * 100_000_000)
    w.abandon()                                              # at 9.75 s wall
    steps = _recovered_steps(tmp_path, shard)
    assert steps[-1] >= 39 - 4


def test_bag_health_says_what_a_damaged_bag_holds(tmp_path):
    from gw_dynamics.bag.shards import bag_health
    a, b = make_shards(tmp_path, n=300)
    a.close()
    b.close()
    merge_shards(sorted(tmp_path.glob('*.mcap')), tmp_path / 'bag')
    topics = ['/sc_a/sensors/mosa_angle', '/sc_b/link/x']
    h = bag_health(tmp_path / 'bag', 100_000_000, topics)
    assert h['complete'] and h['problems'] == [] and h['complete_steps'] == 300
    assert h['messages_readable'] == h['messages_declared'] == 900
    f = tmp_path / 'bag' / 'bag_0.mcap'
    whole = f.read_bytes()
    f.write_bytes(whole[:len(whole) // 2])      # cut in half: the data, not the index, left
    h = bag_health(tmp_path / 'bag', 100_000_000, topics)
    assert not h['complete'] and h['truncated'] and h['problems']
    f.write_bytes(whole[:1200])                 # cut inside the data
    h = bag_health(tmp_path / 'bag', 100_000_000, topics)
    assert not h['complete'] and h['messages_readable'] < 900 and h['complete_steps'] < 300
    assert 'of the 900 its metadata.yaml declares' in '; '.join(h['problems'])
    f.write_bytes(bytes(range(256)) * 40)                          # not a bag at all
    h = bag_health(tmp_path / 'bag', 100_000_000, topics)
    assert not h['complete'] and h['messages_readable'] == 0 and h['complete_steps'] == 0
    assert 'not an MCAP file' in h['problems'][0]
    (tmp_path / 'bag' / 'metadata.yaml').unlink()
    assert 'metadata.yaml is missing' in '; '.join(bag_health(tmp_path / 'bag', 1, [])['problems'])


def _chunks(data: bytes) -> list[tuple[int, int]]:
    """(offset, content length) of the top-level Chunk records (opcode 0x06) of an MCAP file."""
    import struct
    out, o = [], 8
    while o + 9 <= len(data):
        op, ln = struct.unpack_from('<BQ', data, o)
        if op == 0x06:
            out.append((o, ln))
        if op == 0x0F:                           # Data End
            break
        o += 9 + ln
    return out


def _chunked_bag(tmp_path):
    """A merged bag of 900 messages in small (4 kB) chunks: its file and its bytes."""
    a, b = make_shards(tmp_path, n=300)
    a.close()
    b.close()
    merge_shards(sorted(tmp_path.glob('*.mcap')), tmp_path / 'bag', chunk_size=4096)
    f = tmp_path / 'bag' / 'bag_0.mcap'
    return f, f.read_bytes()


def _flip_in_chunk(data: bytearray, chunk: tuple[int, int]) -> None:
    """Flip a bit inside a chunk's compressed records (its framing intact)."""
    o, ln = chunk
    data[o + 9 + ln - 5] ^= 0x40


def test_a_damaged_chunk_is_skipped_and_the_chunks_after_it_read(tmp_path):
    """A flipped byte inside one chunk (its CRC fails) costs that chunk's messages only: the
    reading goes on with the next chunk, the damage is said (its byte offset, the reason),
    and the bag's health counts the steps complete before it."""
    from gw_dynamics.bag.mcapio import Msg, ReadReport, iter_records
    from gw_dynamics.bag.shards import bag_health
    f, whole = _chunked_bag(tmp_path)
    chunks = _chunks(whole)
    assert len(chunks) > 4
    o = chunks[2][0]
    bad = bytearray(whole)
    _flip_in_chunk(bad, chunks[2])
    f.write_bytes(bytes(bad))
    rep = ReadReport()
    got = [(m.channel_id, m.log_time) for m in iter_records(f, rep) if isinstance(m, Msg)]
    good = ReadReport()
    intact = tmp_path / 'intact.mcap'
    intact.write_bytes(whole)
    every = [(m.channel_id, m.log_time) for m in iter_records(intact, good) if isinstance(m, Msg)]
    assert len(every) == 900 and not good.truncated
    lost = [m for m in every if m not in got]
    assert got == [m for m in every if m not in lost]            # the others, in order
    assert 0 < len(lost) < 900 // 4 and got[-1] == every[-1]     # the chunks after it read
    assert rep.truncated and [d[0] for d in rep.damaged] == [o]
    why = rep.damaged[0][1]                      # zstd's own check, or the chunk's CRC
    assert why in ('decompression error: Data corruption detected', 'chunk CRC mismatch')
    assert rep.error == (f'the chunk at byte {o} is damaged ({why}): its messages are skipped, '
                         'the reading went on after it')
    h = bag_health(tmp_path / 'bag', 100_000_000, ['/sc_a/sensors/mosa_angle', '/sc_b/link/x'])
    first_lost = min(t for _, t in lost) // 100_000_000
    assert not h['complete'] and h['messages_readable'] == 900 - len(lost)
    assert h['complete_steps'] <= first_lost + 1 and h['complete_steps'] >= first_lost - 5
    assert h['problems'][0] == rep.error


def test_the_first_chunk_damaged_several_damaged_or_damaged_and_cut(tmp_path):
    """The first chunk holds every channel's definition: damaged, the definitions come from
    the summary section and the later chunks' messages still decode (read_bag). Several
    damaged chunks are summarised; a damaged chunk and then a cut are both said."""
    from gw_dynamics.bag.mcapio import ReadReport, iter_records
    from gw_dynamics.bag.shards import ShardContents
    f, whole = _chunked_bag(tmp_path)
    chunks = _chunks(whole)

    def damage(*which, cut_at=None):
        bad = bytearray(whole)
        for i in which:
            _flip_in_chunk(bad, chunks[i])
        f.write_bytes(bytes(bad[:cut_at]))

    def read():
        rep = ShardContents(f)
        got = [(tp, t) for tp, t, _ in read_bag(f, None, rep)]
        return got, rep

    full, _ = read()
    assert len(full) == 900
    damage(0)
    got, rep = read()
    assert 800 < len(got) < 900 and got[-1] == full[-1] and set(got) <= set(full)
    assert {tp for tp, _ in got} == {tp for tp, _ in full}          # every topic decodes
    assert rep.truncated and rep.error.startswith(f'the chunk at byte {chunks[0][0]} is damaged')
    damage(1, 3, 5)
    got, rep = read()
    assert rep.error.startswith(f'3 chunks are damaged (at bytes {chunks[1][0]}, {chunks[3][0]}, '
                                f'{chunks[5][0]}; the first: ')
    assert rep.error.endswith('their messages are skipped, the reading went on after each')
    assert got[-1] == full[-1]
    damage(1, cut_at=chunks[6][0] + 20)
    r = ReadReport()
    list(iter_records(f, r))
    first, _, then = r.error.partition('; ')
    assert first.startswith(f'the chunk at byte {chunks[1][0]} is damaged') and \
        then == f'record (opcode 0x06, {chunks[6][1]} bytes) cut at byte {chunks[6][0]}', r.error


def test_a_bag_cut_at_its_end_is_damaged_though_every_message_reads(tmp_path):
    """Cut by a few bytes, a bag keeps every message (its Data End record is there) but
    loses its footer and closing magic, and the mcap library refuses it: reported as cut,
    with every message read, never as intact."""
    from gw_dynamics.bag.shards import ShardContents
    a, b = make_shards(tmp_path)
    a.close()
    b.close()
    merge_shards(sorted(tmp_path.glob('*.mcap')), tmp_path / 'bag')
    data = (tmp_path / 'bag' / 'bag_0.mcap').read_bytes()
    whole = ShardContents(tmp_path / 'bag' / 'bag_0.mcap')
    assert sum(1 for _ in read_bag(tmp_path / 'bag' / 'bag_0.mcap', report=whole)) == 600
    assert not whole.truncated
    for cut in (1, 10, 100):
        p = tmp_path / f'cut{cut}.mcap'
        p.write_bytes(data[:-cut])
        rep = ShardContents(p)
        assert sum(1 for _ in read_bag(p, report=rep)) == 600
        assert rep.truncated and 'footer and closing magic are missing' in rep.error, cut
        with open(p, 'rb') as f, pytest.raises(Exception):
            make_reader(f).get_summary()


@pytest.mark.parametrize('text', ['foo: [', 'foo: 1', 'rosbag2_bagfile_information: 3'])
def test_a_metadata_yaml_that_is_not_rosbag2_metadata_is_named(tmp_path, text):
    from gw_dynamics.bag.shards import BagMetadataError, bag_topics, bag_types
    a, b = make_shards(tmp_path)
    a.close()
    b.close()
    merge_shards(sorted(tmp_path.glob('*.mcap')), tmp_path / 'bag')
    (tmp_path / 'bag' / 'metadata.yaml').write_text(text)
    for fn in (bag_types, bag_topics):
        with pytest.raises(BagMetadataError, match='metadata.yaml is not a rosbag2 metadata'):
            fn(tmp_path / 'bag')


def test_a_damaged_first_chunk_without_a_usable_summary_is_counted_not_silent(tmp_path):
    """The first chunk damaged and the summary unusable (its CRC fails, or the file is cut
    before its footer): the later messages of the channels that chunk defined cannot be
    decoded; they are counted in the error, not dropped silently, and nothing raises."""
    from gw_dynamics.bag.shards import ShardContents
    f, whole = _chunked_bag(tmp_path)
    first = _chunks(whole)[0]
    o = first[0]
    bad = bytearray(whole)
    _flip_in_chunk(bad, first)
    summary = bad.rfind(b'/sc_b/link/x')         # a byte of the summary's Channel record
    bad[summary] ^= 0x01
    for data in (bytes(bad), bytes(bad[:-3])):
        f.write_bytes(data)
        rep = ShardContents(f)
        got = list(read_bag(f, None, rep))
        assert got == [] and rep.truncated
        assert rep.error.startswith(f'the chunk at byte {o} is damaged')
        assert rep.error.endswith('messages of channels it no longer defines are left out')
