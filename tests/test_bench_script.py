"""scripts/bench.sh end to end, the kernel against a baseline tree: both kernels run, each
from its own tree's environment, alternately; the JSON holds both sides' rounds and their
ratio. (No speed is asserted: benchmarks live in the benchmark script, not in tests.)"""
import json
import subprocess

from gwtest.runner import REPO


def test_kernel_against_a_baseline_tree(tmp_path):
    out = tmp_path / 'bench.json'
    r = subprocess.run([str(REPO / 'scripts' / 'bench.sh'), '--layouts', 'kernel', '--duration', '5',
                        '--scenario', 'smoke', '--no-split', '--baseline-dir', str(REPO),
                        '--repeat', '2', '--json', str(out)],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    rep = json.loads(out.read_text())
    c = rep['baseline']
    assert c['baseline'] == str(REPO) and c['rounds'] == 2
    assert len(c['tree_loop_rtf']) == len(c['baseline_loop_rtf']) == 2
    assert all(x > 0 for x in c['tree_loop_rtf'] + c['baseline_loop_rtf'])
    assert all(x > 0 for x in c['tree_cpu_s'] + c['baseline_cpu_s'])
    assert c['ratio'] == round(c['tree_median_loop_rtf'] / c['baseline_median_loop_rtf'], 3)
    assert rep['status'] == {'kernel': 'ok'}
    # the progress lines name each side's runs, alternating
    sides = [line.split(': ')[2] for line in r.stderr.splitlines()
             if line.startswith('bench: baseline comparison: ') and 'loop RTF' in line]
    assert sides == ['tree', 'baseline', 'baseline', 'tree']


def test_a_baseline_that_is_not_a_commit_is_exit_2():
    r = subprocess.run([str(REPO / 'scripts' / 'bench.sh'), '--layouts', 'kernel', '--duration', '1',
                        '--baseline', 'no-such-revision-here'], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 2 and 'is not a commit' in r.stderr, r.stderr[-2000:]
    assert 'bench: kernel' not in r.stderr                  # refused before anything ran
