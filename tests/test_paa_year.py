"""scripts/paa_year.sh end to end: a 3-day run, hourly, through the user-facing wrapper.

Asserts on the CSV (exact header, 6 benches x samples rows, plausible values), the figure
and the statistics files; --help and a bad option.
"""
import csv
import json
import math
import os
import subprocess
from collections import Counter
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / 'scripts' / 'paa_year.sh'
HEADER = ['t_s', 'bench', 'remote', 'paa_rad', 'paa_inplane_rad', 'paa_outplane_rad',
          'light_time_s', 'arm_m']
REMOTE = {'A1': 'B', 'A2': 'C', 'B1': 'C', 'B2': 'A', 'C1': 'A', 'C2': 'B'}
N_SAMPLES = 3 * 24 + 1          # 0 .. 3 d every hour, both ends


def _run(*args, timeout=300):
    return subprocess.run([str(SCRIPT), *args], capture_output=True, text=True,
                          timeout=timeout, env=dict(os.environ))


@pytest.fixture(scope='module')
def out(tmp_path_factory):
    d = tmp_path_factory.mktemp('paa_year') / 'out'
    r = _run('--out', str(d), '--days', '3', '--step-s', '3600')
    assert r.returncode == 0, r.stderr[-4000:]
    assert 'wall time' in r.stdout and 'A1' in r.stdout and 'C2' in r.stdout
    return d


def test_csv_header_rows_and_values(out):
    with open(out / 'paa.csv', newline='') as f:
        rows = list(csv.reader(f))
    assert rows[0] == HEADER
    data = rows[1:]
    assert len(data) == 6 * N_SAMPLES
    assert Counter(r[1] for r in data) == {b: N_SAMPLES for b in REMOTE}
    times = sorted({float(r[0]) for r in data})
    assert len(times) == N_SAMPLES and times[0] == 0.0 and times[-1] == 3 * 86400.0
    assert all(b - a == pytest.approx(3600.0) for a, b in zip(times, times[1:]))
    for r in data:
        t, bench, remote = float(r[0]), r[1], r[2]
        paa, ip, op, lt, arm = map(float, r[3:])
        assert REMOTE[bench] == remote
        assert 9.9 < lt < 10.1
        assert 2.95e9 < arm < 3.05e9
        assert lt * 299_792_458.0 == pytest.approx(arm, rel=2e-3)
        assert 1e-7 < paa < 1e-5                     # of order µrad
        assert abs(ip) < 1e-5 and abs(op) < 1e-5
        # components recombine: cos PAA = cos ip cos op
        assert math.sin(paa) ** 2 == pytest.approx(
            math.sin(ip) ** 2 + math.sin(op) ** 2 - (math.sin(ip) * math.sin(op)) ** 2, rel=1e-6)
    # the two ends of each link at the same time: in-plane equal, out-of-plane opposite
    by = {(float(r[0]), r[1]): (float(r[4]), float(r[5])) for r in data}
    for a, b in (('A1', 'B2'), ('B1', 'C2'), ('C1', 'A2')):
        for t in times:
            assert by[(t, a)][0] == pytest.approx(by[(t, b)][0], abs=1e-12)
            assert by[(t, a)][1] == pytest.approx(-by[(t, b)][1], abs=1e-12)


def test_figure_and_stats(out):
    png = (out / 'paa.png').read_bytes()
    assert png[:8] == b'\x89PNG\r\n\x1a\n' and len(png) > 10_000
    st = json.loads((out / 'paa_stats.json').read_text())
    assert st['frame'] == 'sc' and st['n_samples'] == N_SAMPLES and st['columns'] == HEADER
    assert set(st['benches']) == set(REMOTE)
    for name, s in st['benches'].items():
        assert s['remote'] == REMOTE[name]
        for key in ('paa_rad', 'paa_inplane_rad', 'paa_outplane_rad'):
            v = s[key]
            assert v['min'] <= v['mean'] <= v['max']
            assert v['pp'] == pytest.approx(v['max'] - v['min'], rel=1e-9, abs=1e-20)
        assert 1.9e-6 < s['paa_inplane_rad']['mean'] < 2.1e-6
    assert [k['link'] for k in st['links']] == ['A-B', 'B-C', 'C-A']
    assert st['other_frame']['frame'] == 'inertial'
    md = (out / 'paa_stats.md').read_text()
    assert '## Comparison with the reference paper' in md and '| A1 | B |' in md


def test_help_and_bad_usage(tmp_path):
    r = _run('--help', timeout=120)
    assert r.returncode == 0 and '--out' in r.stdout and '--step-s' in r.stdout
    r = _run('--out', str(tmp_path / 'x'), '--days', '-1', timeout=120)
    assert r.returncode == 2 and '--days must be positive' in r.stderr


def test_an_existing_output_is_not_overwritten(out):
    before = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}
    r = _run('--out', str(out), '--days', '1', timeout=120)
    assert r.returncode == 2 and 'exists and is not an empty directory' in r.stderr
    assert {p.name: p.stat().st_mtime_ns for p in out.iterdir()} == before


def test_the_truth_orbits_od_offsets_follow_the_seed(tmp_path):
    """A params file whose dispersions draw the orbit-determination offsets (the acquisition
    scenario's): --seed picks the run seed they are drawn from, the offsets recorded in
    paa_stats.json are that seed's draws (gw_dynamics.framework.dispersions.orbit_offsets);
    the package configuration alone has none, whatever the seed."""
    from gw_dynamics.framework.dispersions import orbit_offsets
    from gw_dynamics.framework.params import load_node_params
    from gw_dynamics.runner.spec import config_files
    scen = REPO / 'gw_dynamics' / 'config' / 'scenarios' / 'acquisition.yaml'
    got = {}
    for seed in (1, 2):
        d = tmp_path / f's{seed}'
        r = _run('--out', str(d), '--days', '1', '--params-file', str(scen), '--seed', str(seed),
                 '-q', timeout=300)
        assert r.returncode == 0, r.stderr[-3000:]
        oc = json.loads((d / 'paa_stats.json').read_text())['orbit_config']
        want = orbit_offsets(load_node_params(config_files() + [scen], '/link_delay',
                                              {'sim.seed': seed}))
        assert (tuple(oc['offset_r_m']), tuple(oc['offset_v_mps'])) == want
        assert max(abs(x) for x in oc['offset_r_m']) > 100.0        # km-scale draws
        got[seed] = oc['offset_r_m']
    assert got[1] != got[2]
    r = _run('--out', str(tmp_path / 'nominal'), '--days', '1', '--seed', '3', '-q', timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    oc = json.loads((tmp_path / 'nominal' / 'paa_stats.json').read_text())['orbit_config']
    assert 'offset_r_m' not in oc and 'offset_v_mps' not in oc
    r = _run('--out', str(tmp_path / 'bad'), '--days', '1', '--seed', '-1', timeout=120)
    assert r.returncode == 2 and '--seed must be >= 0' in r.stderr
