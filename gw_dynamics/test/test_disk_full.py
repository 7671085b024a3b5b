"""A disk that fills: shards keep their readable prefix and are never emptied, the merge
names the bag and 'no space left on device' and leaves no partial bag, the run's outcome is
failed with that error; on a real full file system too (a tmpfs, root only)."""
import errno
import json
import os
import shutil

import pytest

from gw_dynamics.bag import mcapio
from gw_dynamics.bag.codec import codec_for
from gw_dynamics.bag.shards import (ShardContents, ShardWriter, iter_mcap_tolerant, merge_shards,
                                    partial_bag_dirs, read_bag)
from gw_dynamics.framework.outdir import OutputWriteError
from gw_dynamics.runner.spec import NodeSpec
from gw_dynamics.runner.supervisor import Child, Outcome, Supervisor, close_run_bag
from robustness_kit import (STEP_NS, TYPE, fill, make_run, msg, recover, snapshot, tmpfs,
                            write_shards)

ENOSPC_WORDS = 'no space left on device (ENOSPC)'


def disk_fills_after(monkeypatch, budget: int, paths=None):
    """os.write in the MCAP writer accepts ``budget`` more bytes (for files whose name ends
    as one of ``paths``, all when None), then writes what fits and fails with ENOSPC, as
    the kernel does."""
    real = os.write
    left = [budget]
    names = {}

    def write(fd, data):
        if paths is not None:
            if fd not in names:
                names[fd] = os.readlink(f'/proc/self/fd/{fd}')
            if not any(names[fd].endswith(p) for p in paths):
                return real(fd, data)
        if left[0] <= 0:
            raise OSError(errno.ENOSPC, 'No space left on device')
        n = real(fd, bytes(data[:left[0]]))
        left[0] -= n
        return n
    monkeypatch.setattr(mcapio.os, 'write', write)
    return left


def values(path, topic):
    return [codec_for(TYPE).decode(d)[2]['alpha_mosa2_rad']
            for t, _, d in read_bag(path) if t == topic]


def test_a_shard_that_meets_a_full_disk_keeps_its_readable_prefix(tmp_path, monkeypatch):
    path = tmp_path / 'sc_a__plant.mcap'
    w = ShardWriter(path, '/sc_a/plant', flush_bytes=1024)
    w.add_topic('/sc_a/plant/truth', TYPE)
    pre = path.stat().st_size
    disk_fills_after(monkeypatch, 20_000)
    with pytest.raises(OutputWriteError) as e:
        for k in range(10_000):
            w.write('/sc_a/plant/truth', k * STEP_NS, msg(k, 1.0 * k))
            w.advance(k * STEP_NS)
    assert str(e.value) == f'cannot write {path}: {ENOSPC_WORDS}'
    assert e.value.errno == errno.ENOSPC
    size = path.stat().st_size
    assert size == pre + 20_000
    # the process shuts down and closes its shard, the disk has room again: nothing more
    # is appended after a record cut in the middle (which would damage what precedes)
    monkeypatch.undo()
    with pytest.raises(OutputWriteError):
        w.close()
    with pytest.raises(OutputWriteError):
        w.write('/sc_a/plant/truth', 10**12, msg(0, 0.0))
    assert path.stat().st_size == size
    rep = ShardContents(path)
    got = [m.log_time for _, _, m in iter_mcap_tolerant(path, rep)]
    assert rep.truncated and len(got) > 50 and got == [k * STEP_NS for k in range(len(got))]
    assert values(path, '/sc_a/plant/truth') == [1.0 * k for k in range(len(got))]


@pytest.mark.parametrize('budget', [0, 5_000, 'metadata'])
def test_a_merge_onto_a_full_disk_names_the_bag_and_leaves_nothing_half_written(
        tmp_path, monkeypatch, budget):
    shards = write_shards(tmp_path / '.shards', n=2000)
    before = snapshot(tmp_path / '.shards')
    if budget == 'metadata':           # bag_0.mcap complete, metadata.yaml does not fit
        from gw_dynamics.bag import shards as shards_mod
        real_open = os.open

        def open_(p, flags, *a, **kw):
            if str(p).endswith('metadata.yaml'):
                raise OSError(errno.ENOSPC, 'No space left on device', str(p))
            return real_open(p, flags, *a, **kw)
        monkeypatch.setattr(shards_mod.os, 'open', open_)
        target = tmp_path / 'bag' / 'metadata.yaml'
    else:
        disk_fills_after(monkeypatch, budget, paths=['bag_0.mcap'])
        target = tmp_path / 'bag' / 'bag_0.mcap'
    with pytest.raises(OutputWriteError) as e:
        merge_shards(shards, tmp_path / 'bag', chunk_size=4096)
    assert str(e.value) == f'cannot write {target}: {ENOSPC_WORDS}'
    # no bag (not a 0-byte or cut one), no temporary directory, the shards as they were
    assert not (tmp_path / 'bag').exists() and partial_bag_dirs(tmp_path / 'bag') == []
    assert sorted(p.name for p in tmp_path.iterdir()) == ['.shards']
    assert snapshot(tmp_path / '.shards') == before
    # with room again the same shards merge
    monkeypatch.undo()
    res = merge_shards(shards, tmp_path / 'bag')
    assert res.message_count > 3000 and (tmp_path / 'bag' / 'metadata.yaml').is_file()


def test_an_interrupted_merge_leaves_no_bag(tmp_path, monkeypatch):
    shards = write_shards(tmp_path / '.shards', n=500)
    real = mcapio.McapWriter.add_message
    n = [0]

    def add_message(self, *a, **kw):
        n[0] += 1
        if n[0] == 300:
            raise KeyboardInterrupt
        return real(self, *a, **kw)
    monkeypatch.setattr(mcapio.McapWriter, 'add_message', add_message)
    with pytest.raises(KeyboardInterrupt):
        merge_shards(shards, tmp_path / 'bag')
    assert sorted(p.name for p in tmp_path.iterdir()) == ['.shards']


def test_close_run_bag_fails_the_run_with_the_path_and_keeps_the_shards(tmp_path, monkeypatch):
    run = make_run(tmp_path / 'run', n=2000)
    before = snapshot(run / '.shards')
    disk_fills_after(monkeypatch, 3000, paths=['bag_0.mcap'])
    out = Outcome('ok')
    bag = close_run_bag(run, {}, [], out)
    assert out.status == 'failed'
    assert out.errors == [f'bag not finalised: cannot write {run / "bag" / "bag_0.mcap"}: '
                          f'{ENOSPC_WORDS} (the shards are kept in {run / ".shards"}: once the '
                          f'cause is removed, scripts/bag_recover.sh {run} merges them)']
    assert bag['errno'] == 'ENOSPC' and 'no space left on device' in bag['error']
    assert snapshot(run / '.shards') == before and not (run / 'bag').exists()


def test_the_supervisor_says_the_disk_is_full(tmp_path):
    sup = Supervisor(tmp_path, [NodeSpec('plant', 'a', 'plant', '/sc_a', 'x', 'y')],
                     layout='distributed', domain_id=99, n_steps=10, step_ns=1, watchdog_s=1.0,
                     quiet=True)
    full = Child('plant[a]', ['/sc_a/plant'], [], tmp_path / 'a.log', exit_code=1)
    full.log.write_text('Traceback ...\ngw_dynamics.framework.outdir.OutputWriteError: cannot '
                        f'write {tmp_path}/.shards/sc_a__plant.mcap: {ENOSPC_WORDS}\n')
    other = Child('sensors[a]', ['/sc_a/sensors'], [], tmp_path / 'b.log', exit_code=1)
    other.log.write_text('waited for /sc_a/plant/truth\n')
    sup.children = [full, other]
    msg_ = sup.disk_full()
    assert msg_.startswith(f'no space left on device (ENOSPC) on the file system of {tmp_path}: '
                           'plant[a] could not write (see their logs); ')
    assert msg_.endswith(f'the shards written so far are kept in {tmp_path / ".shards"}')
    sup.children = [other]
    assert sup.disk_full() is None


def test_a_run_on_a_really_full_file_system(tmp_path):
    """Root only (a tmpfs; skipped otherwise): the shards of a run fill the disk; the merge
    fails naming the bag, the shards stay intact and readable, no 0-byte or partial file is
    left; recover says the same (exit 1) and succeeds once there is room."""
    with tmpfs(tmp_path / 'fs', '2m') as fs:
        run = make_run(fs / 'run', n=3000)
        before = snapshot(run)
        filler = fill(fs, leave=0)
        out = Outcome('ok')
        bag = close_run_bag(run, {}, [], out)
        assert out.status == 'failed' and 'error' in bag
        assert f'cannot write {run / "bag" / "bag_0.mcap"}: {ENOSPC_WORDS}' in out.errors[0]
        assert snapshot(run) == before                 # nothing added, nothing emptied
        assert not any(p.stat().st_size == 0 for p in run.rglob('*') if p.is_file())
        r = recover(run)
        assert r.returncode == 1, r.stderr
        assert f'recovery failed: cannot write {run / "bag" / "bag_0.mcap"}: {ENOSPC_WORDS}' \
            in r.stderr and 'Traceback' not in r.stderr
        assert {k: v for k, v in snapshot(run).items() if k != '.run/launcher.lock'} == before
        # room again: recovered
        filler.unlink()
        r = recover(run)
        assert r.returncode == 0, r.stderr
        s = json.loads((run / 'summary.json').read_text())
        assert s['status'] == 'recovered' and s['bag']['message_count'] > 5000
        # a full disk while writing summary.json: the bag is there, exit 3 (partial)
        shutil.rmtree(run / 'bag')
        (run / 'summary.json').unlink()
        fill(fs, leave=0)
        r = recover(run)
        # the bag may not fit either: then 1, else 3; never a traceback, never a 0-byte file
        assert r.returncode in (1, 3) and 'no space left on device' in r.stderr, r.stderr
        assert not (run / 'summary.json').exists()
        assert not any(p.stat().st_size == 0 for p in run.rglob('*') if p.is_file())


def test_a_shard_that_is_not_whole_is_a_warning_and_kept(tmp_path):
    """At the end of a run every shard not whole is named with its reason in the outcome's
    warnings and kept in .shards: the killed sensors' (no Data End) and the plant's, whose
    bytes changed after it was closed (its CRC fails, though every message reads)."""
    run = make_run(tmp_path / 'run', n=200)
    shard = run / '.shards' / 'sc_a__plant.mcap'
    data = bytearray(shard.read_bytes())
    i = data.rfind(msg(100, 100.0)[-16:])
    data[i] ^= 0x01
    shard.write_bytes(bytes(data))
    out = Outcome('ok')
    bag = close_run_bag(run, {}, [], out)
    assert bag['message_count'] > 200 and out.status == 'ok'
    assert sorted(bag['shard_problems']) == ['.shards/sc_a__plant.mcap', '.shards/sc_a__sensors.mcap']
    plant = [w for w in out.warnings if w.startswith('shard .shards/sc_a__plant.mcap is not whole')]
    assert len(plant) == 1 and 'does not match its CRC' in plant[0], out.warnings
    assert any(w.startswith('shard .shards/sc_a__sensors.mcap is not whole (the file ends '
                            'without its Data End record') for w in out.warnings), out.warnings
    assert shard.exists()
