"""Checkpoints of the flight modules and what a restarted node rebuilds from
(gw_dynamics.framework.checkpoint; the restart end to end: tests/test_faults.py)."""
import pytest

from gw_dynamics.bag.shards import ShardWriter, merge_shards, read_bag
from gw_dynamics.framework import checkpoint as CK
from gw_dynamics.runner.kernel import Kernel, encode
from gw_dynamics.runner.spec import config_files, scenario_file


def test_a_checkpoint_file_round_trips_and_a_bad_one_is_named(tmp_path):
    p = CK.checkpoint_path(tmp_path, '/sc_a/navigation')
    assert p.name == 'sc_a__navigation.ckpt'
    assert CK.read(p, '/sc_a/navigation', 'r1') is None          # none yet: from step 0
    ck = CK.Checkpoint('/sc_a/navigation', 'r1', 300, 0, {'/sc_a/navigation/solution': 300},
                       CK.snapshot({'x': [1, 2, 3]}))
    CK.write(p, ck)
    back = CK.read(p, '/sc_a/navigation', 'r1')
    assert (back.next_step, back.generation, back.published) == (300, 0, ck.published)
    assert back.module() == {'x': [1, 2, 3]}
    with pytest.raises(CK.CheckpointError, match='not of /sc_b/navigation of run r1'):
        CK.read(p, '/sc_b/navigation', 'r1')
    with pytest.raises(CK.CheckpointError, match='of run r1, not of /sc_a/navigation of run r2'):
        CK.read(p, '/sc_a/navigation', 'r2')
    p.write_bytes(p.read_bytes()[:-5])
    with pytest.raises(CK.CheckpointError, match='cut short'):
        CK.read(p, '/sc_a/navigation', 'r1')
    p.write_bytes(b'garbage')
    with pytest.raises(CK.CheckpointError, match='not a gw-pointing checkpoint'):
        CK.read(p, '/sc_a/navigation', 'r1')


def test_the_lives_of_a_node_are_its_shards_in_order(tmp_path):
    for name in ('sc_a__navigation.r2.mcap', 'sc_a__navigation.mcap', 'sc_a__navigation.r1.mcap',
                 'sc_a__navigation_x.mcap', 'sc_a__dfacs.mcap'):
        (tmp_path / '.shards').mkdir(exist_ok=True)
        (tmp_path / '.shards' / name).write_bytes(b'')
    assert [p.name for p in CK.node_shards(tmp_path, '/sc_a/navigation')] == [
        'sc_a__navigation.mcap', 'sc_a__navigation.r1.mcap', 'sc_a__navigation.r2.mcap']
    assert CK.shard_path(tmp_path, '/sc_a/navigation', 2).name == 'sc_a__navigation.r2.mcap'
    assert CK.shard_key(tmp_path / 'sc_a__navigation.r12.mcap') == ('sc_a__navigation', 12)


def test_a_rebuild_matches_what_the_earlier_life_recorded_and_names_a_difference():
    rb = CK.Rebuild({'/t': [(100, b'a'), (200, b'b')]})
    assert rb.pending() == 2
    assert rb.match('/t', 100, b'a') is True
    assert rb.match('/other', 100, b'z') is False        # never recorded: new
    with pytest.raises(CK.CheckpointError, match='differs from the one its earlier life'):
        rb.match('/t', 200, b'B')
    assert rb.match('/t', 200, b'b') is True and rb.pending() == 0
    assert rb.match('/t', 300, b'c') is False            # beyond what it recorded


@pytest.mark.parametrize('role', ['navigation', 'dfacs'])
def test_a_restored_flight_module_recomputes_the_same_bytes(role):
    """The checkpoint is the module's whole state: restored at step 150 and given the same
    inputs, it makes the unkilled module's outputs, byte for byte (its random streams, its
    filters, its FDIR state and the records it keeps from step to step included)."""
    k = Kernel(config_files() + [scenario_file('paper')], {'sim.duration_s': 40.0}, ['a'])
    unit = next(u for u in k._units if u['name'] == f'/sc_a/{role}')
    mod = unit['mod']
    k.run_loop(150)
    state = CK.snapshot(mod)
    seen = []
    step = mod.step

    def spy(kk, inputs):
        outs = step(kk, inputs)
        seen.append((kk, {p: None if r is None else r.copy() for p, r in inputs.items()}, outs))
        return outs
    mod.step = spy
    k.run_loop(100)
    del mod.step
    ck = CK.Checkpoint(f'/sc_a/{role}', '', 150, 0, {}, state)
    again = ck.module()
    assert again is not mod

    def enc(outs):
        out = []
        for name, value in sorted(outs.items()):
            typ = unit['outputs'][name][1]
            for arr in (value if isinstance(value, list) else (value,)):
                out.append(encode(arr, typ, mod.stamp_ns(name, arr)))
        return out
    n = 0
    for kk, inputs, outs in seen:
        mine = again.step(kk, inputs)
        assert enc(mine) == enc(outs), f'step {kk}'
        n += len(outs)
    assert n >= 100


def test_a_restarted_lifes_shard_continues_the_killed_one_in_the_merge(tmp_path):
    """A killed life's shard (cut, no counts) and its restarted life's (the rest, declaring
    the node's totals and what it continues): one complete bag, the messages in the order an
    unkilled node's shard has them, no topic's count unknown."""
    d = tmp_path / '.shards'
    t = '/sc_a/navigation/solution'
    e = '/sc_a/fdir/events'
    old = ShardWriter(d / 'sc_a__navigation.mcap', '/sc_a/navigation')
    for w in (old,):
        w.add_topic(t, 'gw_msgs/NavSolution')
        w.add_topic(e, 'gw_msgs/FdirEvent')
    for k in range(5):
        old.write(e if k == 3 else t, k * 100, bytes([k]))
        if k == 3:
            old.write(t, k * 100, b'\x03t')
        old.advance((k + 1) * 100)
    old.flush()
    old.abandon()                           # killed: no closing record
    new = ShardWriter(d / 'sc_a__navigation.r1.mcap', '/sc_a/navigation',
                      base_counts={t: 5, e: 1})
    new.add_topic(t, 'gw_msgs/NavSolution')
    new.add_topic(e, 'gw_msgs/FdirEvent')
    new.write(e, 500, b'\x05e')
    new.write(t, 500, b'\x05')
    new.close({'generation': 1, 'continues': ['sc_a__navigation.mcap']})
    res = merge_shards(sorted(d.glob('*.mcap')), tmp_path / 'bag')
    assert res.truncated == [] and res.restarted == [str(d / 'sc_a__navigation.mcap')]
    assert {k: (v['published'], v['recorded'], v['published_complete'])
            for k, v in res.topics.items()} == {t: (6, 6, True), e: (2, 2, True)}
    got = [(topic, ts) for topic, ts, _ in read_bag(tmp_path / 'bag')]
    # at equal times a shard holds its topics in name order (events before the solution)
    assert got == [(t, 0), (t, 100), (t, 200), (e, 300), (t, 300), (t, 400), (e, 500), (t, 500)]


def test_a_restart_is_under_way_until_a_watchdog_time_after_it_rejoined(tmp_path):
    """The neighbours' watchdogs hold off while a node restarts, and for one watchdog time
    after it rejoined: they have been stalled since the kill, and a restart that took about
    a watchdog time (a loaded host) once had them stop the run in the moment the loop
    needed to flow again. A stopped restart (the node is not restarted) holds nothing."""
    import json
    from gw_dynamics.framework.checkpoint import restart_record_path, restart_under_way
    now, startup, watchdog = 1000.0, 120.0, 10.0
    assert not restart_under_way(tmp_path, now, startup, watchdog)       # no record at all
    assert not restart_under_way(None, now, startup, watchdog)
    rec = restart_record_path(tmp_path, '/sc_a/navigation')
    rec.parent.mkdir(parents=True)

    def record(life, **kw):
        rec.write_text(json.dumps({'node': '/sc_a/navigation', 'lives': [life], **kw}))
        return restart_under_way(tmp_path, now, startup, watchdog)
    assert record({'life': 1, 'wall_restarted': now - 119.0})            # still loading
    assert not record({'life': 1, 'wall_restarted': now - 121.0})        # beyond start-up
    rejoined = {'life': 1, 'wall_restarted': now - 30.0, 'rejoined_at_step': 260}
    assert record({**rejoined, 'wall_rejoined': now - 9.0})              # just rejoined
    assert not record({**rejoined, 'wall_rejoined': now - 11.0})         # a watchdog later
    assert not record({'life': 1, 'wall_restarted': now - 1.0}, stopped=True)
    rec.write_text('{"lives": [')                                        # half written
    assert not restart_under_way(tmp_path, now, startup, watchdog)
