"""Unit tests of the test API itself (tests/gwtest) and of the bag comparison used by replay:
synthetic histories and a small bag written with the project's shard writer; no ROS."""
from pathlib import Path

import numpy as np
import pytest

from gwtest import (Bag, History, assert_always, assert_close_to_reference,
                    assert_identical_to_reference, assert_never, assert_no_reorder_no_drop,
                    wait_for)

STEP_NS = 100_000_000


def hist(values, steps=None, topic='/sc_a/x', step_ns=STEP_NS):
    """A History of records with a 'step' and a scalar 'v' (and a 3-vector 'w')."""
    dt = np.dtype([('step', '<u4'), ('v', '<f8'), ('w', '<f8', (3,))])
    steps = list(range(len(values))) if steps is None else steps
    h = History(topic, 'gw_msgs/msg/Test')
    for k, v in zip(steps, values):
        r = np.zeros((), dtype=dt)
        r['step'], r['v'], r['w'] = k, v, (v, 2 * v, 3 * v)
        h.records.append(r)
        h.log_ns.append(k * step_ns)
        h.stamp_ns.append(k * step_ns)
        h.raw.append(r.tobytes())
    return h


def test_wait_for_finds_the_first_match_in_the_window():
    h = hist([0, 1, 2, 3, 4, 5, 6, 7])
    m = wait_for(h, lambda r: r['v'] >= 3, within_steps=5)
    assert (m.index, m.step, m.t_s) == (3, 3, pytest.approx(0.3))
    m = wait_for(h, lambda r: r['v'] >= 3, after_step=5, within_steps=1)
    assert m.step == 5


def test_wait_for_fails_outside_the_window_and_says_so():
    h = hist([0, 1, 2, 3, 4, 5, 6, 7])
    with pytest.raises(AssertionError, match=r'/sc_a/x: no message v>=6 in steps 0\.\.4 \(5 messages'):
        wait_for(h, lambda r: r['v'] >= 6, within_steps=4, what='v>=6')
    with pytest.raises(AssertionError):
        wait_for(h, lambda r: r['v'] > 100)


def test_always_and_never_name_the_first_offending_step():
    h = hist([0, 1, 2, 9, 4])
    assert_always(h, lambda r: r['v'] < 5, to_step=2)
    with pytest.raises(AssertionError, match='fails at step 3'):
        assert_always(h, lambda r: r['v'] < 5, what='v<5')
    with pytest.raises(AssertionError, match='step 3'):
        assert_never(h, lambda r: r['v'] > 5)
    with pytest.raises(AssertionError, match='no message'):
        assert_always(h, lambda r: True, from_step=10)
    # "up to step N" needs the history to reach step N
    assert_always(h, lambda r: True, to_step=4)
    with pytest.raises(AssertionError, match='ends at step 4, before step 9'):
        assert_always(h, lambda r: True, to_step=9)


def test_no_reorder_no_drop_detects_each_defect():
    assert_no_reorder_no_drop(hist([0] * 5), STEP_NS, n_steps=5)
    with pytest.raises(AssertionError, match='no message at all'):
        assert_no_reorder_no_drop(hist([]), STEP_NS)
    with pytest.raises(AssertionError, match='expected 6'):
        assert_no_reorder_no_drop(hist([0] * 5), STEP_NS, n_steps=6)
    with pytest.raises(AssertionError, match='step 2 dropped'):
        assert_no_reorder_no_drop(hist([0] * 4, steps=[0, 1, 3, 4]), STEP_NS)
    with pytest.raises(AssertionError, match='repeated or out of order'):
        assert_no_reorder_no_drop(hist([0] * 4, steps=[0, 1, 1, 2]), STEP_NS)
    with pytest.raises(AssertionError, match='step 1 comes later: out of order'):
        assert_no_reorder_no_drop(hist([0] * 3, steps=[0, 2, 1]), STEP_NS)
    bad = hist([0] * 3)
    bad.stamp_ns[1] += 1
    with pytest.raises(AssertionError, match='stamped'):
        assert_no_reorder_no_drop(bad, STEP_NS)
    bad = hist([0] * 3)
    bad.log_ns[2] -= 5
    with pytest.raises(AssertionError, match='logged'):
        assert_no_reorder_no_drop(bad, STEP_NS)


def test_close_to_reference_on_scalars_and_vectors():
    ref = hist([1.0, 2.0, 3.0, 4.0])
    new = hist([1.0, 2.0 + 1e-9, 3.0, 4.0])
    assert assert_close_to_reference(new, ref, 'v', atol=1e-8) == pytest.approx(1e-9, rel=1e-3)
    with pytest.raises(AssertionError, match=r'v at step 1'):
        assert_close_to_reference(new, ref, 'v', atol=1e-10)
    # vectors: the offending element is named; the relative tolerance scales with |ref|
    with pytest.raises(AssertionError, match=r'w\[2\] at step 1'):
        assert_close_to_reference(new, ref, 'w', atol=2.5e-9)
    assert_close_to_reference(new, ref, 'w', rtol=2e-9)
    # NaN never passes
    nan = hist([1.0, np.nan, 3.0, 4.0])
    with pytest.raises(AssertionError):
        assert_close_to_reference(nan, ref, 'v', atol=1.0)
    with pytest.raises(AssertionError, match='4 steps of the reference are missing'):
        assert_close_to_reference(hist([1.0], steps=[9]), ref, 'v')
    with pytest.raises(AssertionError, match='no common step'):
        assert_close_to_reference(hist([1.0], steps=[9]), ref, 'v', partial=True)
    # a history cut short is not "close to the reference" ...
    with pytest.raises(AssertionError, match='first: step 2'):
        assert_close_to_reference(hist([1.0, 2.0]), ref, 'v', atol=1.0)
    # ... unless asked for the common steps only
    assert assert_close_to_reference(hist([1.0, 2.0]), ref, 'v', partial=True) == 0.0


def test_identical_to_reference():
    assert_identical_to_reference(hist([1, 2, 3]), hist([1, 2, 3]))
    with pytest.raises(AssertionError, match='message 1'):
        assert_identical_to_reference(hist([1, 5, 3]), hist([1, 2, 3]))
    with pytest.raises(AssertionError, match='reference has 3'):
        assert_identical_to_reference(hist([1, 2]), hist([1, 2, 3]))
    late = hist([1, 2, 3])
    late.log_ns[2] += 1
    with pytest.raises(AssertionError, match='message 2 logged at'):
        assert_identical_to_reference(late, hist([1, 2, 3]))


# ----------------------------------------------------------------------------- on a real bag
def write_bag(path: Path, n: int, tweak=None, drop=()) -> Path:
    """A bag of n steps of gw_msgs/NodeStatus-free per-step Clock and ActuatorCommand
    messages, written as the nodes write them (shard -> merge)."""
    from gw_dynamics.bag.shards import ShardWriter, merge_shards
    from gw_dynamics.bag.codec import codec_for
    c = codec_for('gw_msgs/ActuatorCommand')
    sw = ShardWriter(path / 'shards' / 'a.mcap', '/sc_a/dfacs')
    sw.add_topic('/sc_a/dfacs/cmd', 'gw_msgs/ActuatorCommand')
    for k in range(n):
        if k in drop:
            continue
        arr = c.template('')
        arr[0]['step'] = k
        arr[0]['t_thr_b_nm'] = (1e-6 * k, 0.0, 0.0)
        if tweak is not None:
            tweak(k, arr[0])
        sw.write('/sc_a/dfacs/cmd', k * STEP_NS, c.encode(k * STEP_NS, arr, ''))
        sw.advance(k * STEP_NS)
    sw.close()
    merge_shards([path / 'shards' / 'a.mcap'], path / 'bag')
    return path / 'bag'


def test_bag_histories_and_the_replay_comparison(tmp_path):
    from gw_dynamics.bag.diff import compare_bags
    ref = write_bag(tmp_path / 'ref', 50)
    same = write_bag(tmp_path / 'same', 50)

    def tweak(k, r):
        if k >= 30:
            r['t_thr_b_nm'][2] = 1e-9
    other = write_bag(tmp_path / 'other', 50, tweak)
    h = Bag(ref).history('/sc_a/dfacs/cmd')
    assert_no_reorder_no_drop(h, STEP_NS, n_steps=50)
    assert h.field('t_thr_b_nm').shape == (50, 3) and h.at_step(7)['step'] == 7
    assert wait_for(h, lambda r: r['t_thr_b_nm'][0] > 2e-5, within_steps=30).step == 21
    assert_identical_to_reference(Bag(same).history('/sc_a/dfacs/cmd'), h)

    d = compare_bags(ref, same, ['/sc_a/dfacs/cmd'])['/sc_a/dfacs/cmd']
    assert d.identical and d.recorded == d.replayed == 50
    d = compare_bags(ref, other, ['/sc_a/dfacs/cmd'])['/sc_a/dfacs/cmd']
    assert not d.identical
    assert (d.first_index, d.first_step, d.field) == (30, 30, 't_thr_b_nm[2]')
    assert (d.recorded_value, d.replayed_value) == (0.0, 1e-9) and d.differing == 20
    assert 'step 30' in d.line() and 't_thr_b_nm[2]' in d.line()
    # over the first 3 s only: identical
    assert compare_bags(ref, other, ['/sc_a/dfacs/cmd'], 30 * STEP_NS)['/sc_a/dfacs/cmd'].identical
    # a shorter replay is a difference against a complete recording, not against a cut one
    short = write_bag(tmp_path / 'short', 40)
    d = compare_bags(ref, short, ['/sc_a/dfacs/cmd'])['/sc_a/dfacs/cmd']
    assert not d.identical and d.first_index == 40 and '40 replayed' in d.note
    d = compare_bags(short, ref, ['/sc_a/dfacs/cmd'], reference_complete=False)['/sc_a/dfacs/cmd']
    assert d.identical and 'has 40 of the 50' in d.note


def test_a_truncated_bag_reads_its_prefix(tmp_path):
    from gw_dynamics.bag.shards import ShardContents, read_bag
    ref = write_bag(tmp_path / 'ref', 20000)       # several chunks
    data = (ref / 'bag_0.mcap').read_bytes()
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes(data[:len(data) // 2])
    rep = ShardContents(cut)
    got = [log for _, log, _ in read_bag(cut, report=rep)]
    assert rep.truncated and rep.error
    assert 0 < len(got) < 20000 and got == [k * STEP_NS for k in range(len(got))]


def test_replay_names_a_gap_in_a_played_topic(tmp_path):
    """scan_steps (replay's input check): the complete steps before a gap, and the gap named."""
    from gw_dynamics.runner.replay_cli import scan_steps
    bag = write_bag(tmp_path / 'gap', 50, drop={20})
    n, rep, breaks = scan_steps(bag, ['/sc_a/dfacs/cmd'], STEP_NS)
    assert n == 20 and not rep.truncated
    assert breaks == ['/sc_a/dfacs/cmd: step 20 missing (next message is step 21)']
    n, _, breaks = scan_steps(write_bag(tmp_path / 'ok', 50), ['/sc_a/dfacs/cmd'], STEP_NS)
    assert n == 50 and breaks == []
