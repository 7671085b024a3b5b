"""--out checks (prepare_out_dir) and atomic end-of-run files (atomic_write_text): every
failure is an OutDirError / OutputWriteError naming the path and the reason in plain words;
a failed write leaves the previous file (or none), never a truncated or 0-byte one."""
import errno
import os

import pytest

from gw_dynamics.framework import outdir
from gw_dynamics.framework.outdir import (OutDirError, OutputWriteError, atomic_write_text,
                                       prepare_out_dir)
from robustness_kit import fill, tmpfs

TOOL = 'gw_test'


def leftovers(d):
    return sorted(p.name for p in d.iterdir()) if d.is_dir() else None


# ------------------------------------------------------------------------ prepare_out_dir
def test_a_new_nested_directory_is_created_empty_and_resolved(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    out = prepare_out_dir('x/../runs/new/deep', TOOL)
    assert out == (tmp_path / 'runs' / 'new' / 'deep').resolve() and out.is_absolute()
    assert out.is_dir() and leftovers(out) == []          # the probe file is gone
    # an existing empty directory is fine too
    assert prepare_out_dir(out, TOOL) == out and leftovers(out) == []


def test_an_existing_non_empty_directory_is_refused(tmp_path):
    (tmp_path / 'run').mkdir()
    (tmp_path / 'run' / 'summary.json').write_text('{}')
    with pytest.raises(OutDirError) as e:
        prepare_out_dir(tmp_path / 'run', TOOL)
    assert str(e.value) == f'output directory {tmp_path / "run"} exists and is not empty'
    assert isinstance(e.value, ValueError) and e.value.path == tmp_path / 'run'
    assert leftovers(tmp_path / 'run') == ['summary.json']


def test_an_existing_file_is_refused(tmp_path):
    f = tmp_path / 'out'
    f.write_text('keep me')
    with pytest.raises(OutDirError, match='exists and is a file, not a directory') as e:
        prepare_out_dir(f, TOOL)
    assert str(f) in str(e.value) and f.read_text() == 'keep me'


def test_a_parent_that_is_a_file_is_refused(tmp_path):
    f = tmp_path / 'notes.txt'
    f.write_text('x')
    with pytest.raises(OutDirError) as e:
        prepare_out_dir(f / 'a' / 'run', TOOL)
    assert str(e.value) == (f'cannot create output directory {f / "a" / "run"}: {f} is a file, '
                            'not a directory')
    assert f.read_text() == 'x'


def test_a_name_too_long_for_the_file_system_is_refused(tmp_path):
    name_max = os.pathconf(tmp_path, 'PC_NAME_MAX')
    long = 'r' * (name_max + 1)
    with pytest.raises(OutDirError) as e:
        prepare_out_dir(tmp_path / long / 'run', TOOL)
    msg = str(e.value)
    assert 'ENAMETOOLONG' in msg and 'file name too long' in msg and str(tmp_path) in msg
    assert f'{name_max + 1} bytes long' in msg and leftovers(tmp_path) == []
    # a name at the limit is fine
    assert prepare_out_dir(tmp_path / ('r' * name_max), TOOL).is_dir()
    # the whole path too long (every name short)
    deep = tmp_path.joinpath(*(['d' * 200] * (os.pathconf(tmp_path, 'PC_PATH_MAX') // 200 + 1)))
    with pytest.raises(OutDirError, match='ENAMETOOLONG'):
        prepare_out_dir(deep, TOOL)
    assert leftovers(tmp_path) == ['r' * name_max]


def test_a_read_only_place_is_refused(tmp_path):
    """A real read-only place: a read-only tmpfs as root (chmod does not stop root), a
    0o555 directory otherwise. The directory itself and a directory to create under it."""
    ro = tmp_path / 'ro'
    if os.geteuid() == 0:
        cm = tmpfs(ro, '1m', 'ro')
        words = 'read-only file system (EROFS)'
    else:
        ro.mkdir()
        ro.chmod(0o555)
        cm = None
        words = 'permission denied'
    try:
        if cm is not None:
            cm.__enter__()
        with pytest.raises(OutDirError) as e:
            prepare_out_dir(ro, TOOL)                       # exists, empty, not writable
        assert str(e.value).startswith(f'output directory {ro} is not writable: ') and \
            words in str(e.value)
        with pytest.raises(OutDirError) as e:
            prepare_out_dir(ro / 'new' / 'run', TOOL)       # to be created under it
        assert str(e.value).startswith(f'cannot create output directory {ro / "new" / "run"} '
                                       f'(in {ro}): ') and words in str(e.value)
        assert leftovers(ro) == []
    finally:
        if cm is not None:
            cm.__exit__(None, None, None)
        else:
            ro.chmod(0o755)


def test_permission_denied_is_said_and_what_was_created_is_removed(tmp_path, monkeypatch):
    """The same code paths whoever runs the tests (root ignores permissions): the kernel's
    answer simulated."""
    real_mkdir = os.mkdir

    def mkdir(p, *a, **kw):
        if str(p).endswith('/locked'):
            raise PermissionError(errno.EACCES, 'Permission denied', str(p))
        return real_mkdir(p, *a, **kw)
    monkeypatch.setattr(outdir.os, 'mkdir', mkdir)
    with pytest.raises(OutDirError) as e:
        prepare_out_dir(tmp_path / 'a' / 'b' / 'locked' / 'run', TOOL)
    assert f'cannot create output directory {tmp_path}/a/b/locked/run (in {tmp_path}/a/b): ' \
        f'permission denied (no write permission in {tmp_path}/a/b)' == str(e.value)
    assert leftovers(tmp_path) == []                       # a/ and a/b/ removed again
    monkeypatch.undo()

    real_open = os.open

    def deny_probe(p, flags, *a, **kw):
        if '-write-probe-' in str(p):
            raise PermissionError(errno.EACCES, 'Permission denied', str(p))
        return real_open(p, flags, *a, **kw)
    monkeypatch.setattr(outdir.os, 'open', deny_probe)
    with pytest.raises(OutDirError, match='is not writable: permission denied'):
        prepare_out_dir(tmp_path / 'new', TOOL)
    assert leftovers(tmp_path) == []


def test_a_full_disk_is_said_before_the_run_starts(tmp_path, monkeypatch):
    def full(fd, data):
        raise OSError(errno.ENOSPC, 'No space left on device')
    monkeypatch.setattr(outdir.os, 'write', full)
    with pytest.raises(OutDirError) as e:
        prepare_out_dir(tmp_path / 'run', TOOL)
    assert str(e.value) == (f'output directory {tmp_path / "run"} is not writable: no space '
                            'left on device (ENOSPC)')
    assert leftovers(tmp_path) == []


# ------------------------------------------------------------------------ atomic writes
def test_atomic_write_replaces_the_file_whole(tmp_path):
    p = tmp_path / 'summary.json'
    atomic_write_text(p, '{"status": "ok"}\n')
    atomic_write_text(p, '{"status": "ok", "metrics": {}}\n')
    assert p.read_text() == '{"status": "ok", "metrics": {}}\n'
    assert leftovers(tmp_path) == ['summary.json'] and oct(p.stat().st_mode & 0o777) == '0o644'


@pytest.mark.parametrize('fail_after', [0, 10])
def test_a_write_that_fails_leaves_the_previous_file(tmp_path, monkeypatch, fail_after):
    """ENOSPC at the first byte or in the middle: the previous summary.json stays whole,
    no temporary file is left, the error names the file and says no space left."""
    p = tmp_path / 'summary.json'
    atomic_write_text(p, '{"status": "ok"}\n')
    real_write = os.write
    written = [0]

    def write(fd, data):
        if written[0] >= fail_after:
            raise OSError(errno.ENOSPC, 'No space left on device')
        n = real_write(fd, bytes(data[:fail_after - written[0]]))
        written[0] += n
        return n
    monkeypatch.setattr(outdir.os, 'write', write)
    with pytest.raises(OutputWriteError) as e:
        atomic_write_text(p, '{"status": "ok", "metrics": {"a": 1}}\n' * 100)
    assert str(e.value) == f'cannot write {p}: no space left on device (ENOSPC)'
    assert isinstance(e.value, OSError) and e.value.errno == errno.ENOSPC
    assert e.value.filename == str(p)
    assert p.read_text() == '{"status": "ok"}\n' and leftovers(tmp_path) == ['summary.json']
    # no previous file: none after the failure either (not a 0-byte one)
    with pytest.raises(OutputWriteError):
        atomic_write_text(tmp_path / 'other.json', 'x' * 100)
    assert leftovers(tmp_path) == ['summary.json']


def test_a_failed_fsync_or_rename_leaves_the_previous_file(tmp_path, monkeypatch):
    p = tmp_path / 'summary.json'
    p.write_text('old\n')
    monkeypatch.setattr(outdir.os, 'fsync', lambda fd: (_ for _ in ()).throw(
        OSError(errno.EIO, 'Input/output error')))
    with pytest.raises(OutputWriteError, match=r'cannot write .*summary.json: input/output '
                       r'error \(EIO\)'):
        atomic_write_text(p, 'new\n')
    assert p.read_text() == 'old\n' and leftovers(tmp_path) == ['summary.json']


def test_atomic_write_on_a_really_full_file_system(tmp_path):
    """A tmpfs filled to the last byte (root only; skipped otherwise)."""
    with tmpfs(tmp_path / 'fs', '256k') as fs:
        p = fs / 'summary.json'
        atomic_write_text(p, '{"status": "ok"}\n')
        fill(fs)
        with pytest.raises(OutputWriteError) as e:
            atomic_write_text(p, '{"status": "ok", "metrics": {}}\n' * 2000)
        assert str(e.value) == f'cannot write {p}: no space left on device (ENOSPC)'
        assert p.read_text() == '{"status": "ok"}\n'
        assert sorted(x.name for x in fs.iterdir()) == ['filler', 'summary.json']
        # prepare_out_dir says it too, before anything is started
        with pytest.raises(OutDirError, match='no space left on device'):
            prepare_out_dir(fs / 'run', TOOL)
        assert sorted(x.name for x in fs.iterdir()) == ['filler', 'summary.json']
