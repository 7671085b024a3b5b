"""Bad places to write: --out at a file, under a file, with a name too long, on a read-only
or a full file system. Each is a one-line error naming the path and the reason, no
traceback, and nothing half-written (issue 14, item 5)."""
import pytest

from gwtest.fs import tmpfs
from gwtest.runner import run


@pytest.mark.parametrize('script', ['run.sh', 'replay.sh'])
@pytest.mark.parametrize('case', ['file', 'under_file', 'too_long'])
def test_out_at_a_bad_place_is_exit_2_with_the_reason(tmp_path, script, case):
    f = tmp_path / 'a_file'
    f.write_text('keep me')
    out = {'file': f, 'under_file': f / 'run', 'too_long': tmp_path / ('x' * 300)}[case]
    why = {'file': 'is a file', 'under_file': 'is a file', 'too_long': 'too long'}[case]
    args = ['--scenario', 'smoke', '--duration', '1'] if script == 'run.sh' else \
        [str(tmp_path / 'no_such_run'), '--nodes', 'navigation']
    r = run(out, *args, script=script, timeout=120)
    assert r.returncode == 2, r.stderr[-2000:]
    assert why in r.stderr and 'Traceback' not in r.stderr, r.stderr[-2000:]
    assert f.read_text() == 'keep me'


def test_out_on_a_read_only_file_system(tmp_path):
    with tmpfs(tmp_path / 'ro', '1m', 'ro') as ro:
        r = run(ro / 'run', '--scenario', 'smoke', '--duration', '1', timeout=120)
        assert r.returncode == 2 and 'read-only' in r.stderr, r.stderr[-2000:]
        assert 'Traceback' not in r.stderr


def test_a_run_that_fills_the_disk_fails_cleanly(tmp_path):
    """The disk fills during the run: exit 1 naming "no space left on device" and the path,
    no traceback, no 0-byte summary.json or bag, the shards written so far kept."""
    with tmpfs(tmp_path / 'fs', '1m') as fs:
        out = fs / 'run'
        r = run(out, '--scenario', 'smoke', '--duration', '60', timeout=300)
        assert r.returncode == 1, r.stderr[-3000:]
        assert 'no space left on device (ENOSPC)' in r.stderr and str(out) in r.stderr
        # the run's own diagnosis (not only the merge's): the file system and who failed
        assert f'no space left on device (ENOSPC) on the file system of {out}: ' in r.stderr
        assert 'Traceback' not in r.stderr, r.stderr[-3000:]
        for name in ('summary.json', 'bag/bag_0.mcap', 'bag/metadata.yaml'):
            p = out / name
            assert not p.exists() or p.stat().st_size > 0, f'{name} is empty'
        assert not list((out / '.run' / 'progress').glob('.*.tmp'))
        kept = [p for p in (out / '.shards').glob('*.mcap') if p.stat().st_size > 0]
        assert kept, 'the shards written so far are gone'
        assert 'scripts/bag_recover.sh' in r.stderr


def test_a_report_of_a_run_on_a_read_only_file_system_says_so_first(tmp_path):
    """report.sh writes into the run directory: on a read-only one it says so before it
    computes anything (it once computed the metrics, then printed the workers' tracebacks),
    exit 1, the run untouched."""
    import shutil
    import subprocess

    from gwtest.runner import REPO
    src = run(tmp_path / 'src', '--scenario', 'smoke', '--duration', '2', '--no-report',
              timeout=120).check_ok()
    with tmpfs(tmp_path / 'ro', '20m') as ro:
        shutil.copytree(src.dir, ro / 'run')
        before = sorted(p.relative_to(ro) for p in ro.rglob('*'))
        m = subprocess.run(['mount', '-o', 'remount,ro', str(ro)], capture_output=True, text=True)
        assert m.returncode == 0, m.stderr
        r = subprocess.run([str(REPO / 'scripts' / 'report.sh'), str(ro / 'run')],
                           capture_output=True, text=True, timeout=120)
        assert r.returncode == 1, r.stderr[-2000:]
        assert r.stderr.strip() == (f'report: cannot write into {ro / "run"}: read-only file '
                                    'system (EROFS); the report and the metrics go there (copy '
                                    'the run directory somewhere writable); nothing done')
        assert sorted(p.relative_to(ro) for p in ro.rglob('*')) == before
