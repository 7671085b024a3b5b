"""The pure helpers of scripts/bench.sh (gw_dynamics.runner.bench): results from run summaries,
the JSON object, the table, the options."""
import json

import pytest

from gw_dynamics.runner import bench as B


def fake_summary(layout, rtf, loop_rtf, lost=None):
    return {
        'status': 'ok', 'errors': [], 'layout': layout, 'sim_s': 50.0, 'n_steps': 500,
        'steps_done': 500, 'real_time_factor': rtf, 'loop_real_time_factor': loop_rtf,
        'wall_s': 50.0 / rtf, 'loop_wall_s': 50.0 / loop_rtf, 'cpu_s': 80.0, 'peak_rss_kb': 300_000,
        'processes': [{'process': 'p1', 'max_rss_kb': 100_000}, {'process': 'p2', 'max_rss_kb': 300_000}],
        'bag': {'message_count': 9000, 'lost': lost or {}},
    }


def test_ros_result_from_a_summary():
    r = B.ros_result(fake_summary('distributed', 2.0, 2.5, {'/sc_a/nav': 2, '/clock': 1}), 31.23456)
    assert r['rtf'] == 2.0 and r['loop_rtf'] == 2.5
    assert r['wall_s'] == 25.0 and r['loop_wall_s'] == 20.0 and r['cpu_s'] == 80.0
    assert r['peak_rss_kb'] == 300_000 and r['sum_rss_kb'] == 400_000 and r['processes'] == 2
    assert r['lost_messages'] == 3 and r['lost_topics'] == {'/sc_a/nav': 2, '/clock': 1}
    assert r['outer_wall_s'] == 31.235
    r = B.ros_result({'status': 'failed', 'layout': 'composed'})        # a broken run
    assert r['rtf'] is None and r['lost_messages'] is None and r['sum_rss_kb'] is None


def test_kernel_result_and_split():
    r = B.kernel_result(50.0, 500, 1.0, 4.0, 4.5, 200_000,
                        {'plant': 2.0, 'sensors': 0.5, 'navigation': 1.0, 'dfacs': 0.3,
                         'link_delay': 0.1})
    assert r['rtf'] == 10.0 and r['loop_rtf'] == 12.5 and r['wall_s'] == 5.0
    sp = r['step_split']
    assert sp['plant'] == {'s': 2.0, 'us_per_step': 4000.0, 'fraction': 0.5}
    assert sp['kernel_loop']['s'] == pytest.approx(0.1)
    assert sum(v['fraction'] for v in sp.values()) == pytest.approx(1.0)
    assert 'step_split' not in B.kernel_result(50.0, 500, 1.0, 4.0, 4.5, 1)


def test_assemble_and_table():
    res = {'distributed': B.ros_result(fake_summary('distributed', 1.5, 1.8, {'/x': 4})),
           'composed': B.ros_result(fake_summary('composed', 3.0, 4.0)),
           'kernel': B.kernel_result(50.0, 500, 1.0, 4.0, 4.5, 200_000, {'plant': 1.0})}
    machine = {'nproc': 2, 'cpu_model': 'Test CPU', 'loadavg_at_start': [0.1, 0.2, 0.3]}
    rep = B.assemble(res, 50.0, machine, scenario='paper', seed=3, spacecraft=['a'])
    assert rep['distributed_rtf'] == 1.5 and rep['distributed_loop_rtf'] == 1.8
    assert rep['composed_rtf'] == 3.0 and rep['kernel_rtf'] == 12.5 and rep['kernel_total_rtf'] == 10.0
    assert rep['wall_s'] == {'distributed': 50 / 1.5, 'composed': 50 / 3.0, 'kernel': 5.0}
    assert rep['cpu_s']['kernel'] == 4.5 and rep['peak_rss_kb']['kernel'] == 200_000
    assert rep['lost_messages'] == {'distributed': 4, 'composed': 0, 'kernel': 0}
    assert rep['duration_s'] == 50.0 and rep['machine']['nproc'] == 2
    assert 'plant' in rep['kernel_step_split']
    json.dumps(rep)                                                    # serialisable
    t = B.format_table(rep)
    lines = t.splitlines()
    rows = {ln.split()[0]: ln.split() for ln in lines
            if len(ln.split()) == 12 and ln.split()[0] in B.LAYOUTS}
    assert list(rows) == ['distributed', 'composed', 'kernel']
    assert rows['composed'][2:4] == ['3.00', '4.00'] and rows['kernel'][3] == '12.50'
    assert rows['distributed'][-1] == '4'
    assert 'Test CPU' in t and 'us/step' in t
    # a subset of layouts: the others are None in the object and absent from the table
    rep = B.assemble({'kernel': res['kernel']}, 50.0, machine)
    assert rep['distributed_rtf'] is None and rep['composed_rtf'] is None
    assert 'distributed' not in B.format_table(rep)


def test_parse_options():
    a = B.parse(['--duration', '50', '--layouts', 'kernel,composed', '--spacecraft', 'a,b'])
    assert a.duration == 50.0 and a.layouts == ['kernel', 'composed'] and a.spacecraft == ['a', 'b']
    a = B.parse([])
    assert a.duration == B.DEFAULT_DURATION_S and a.layouts == list(B.DEFAULT_LAYOUTS) and a.spacecraft is None
    assert B.parse(["--layouts", "spacecraft"]).layouts == ["spacecraft"]
    with pytest.raises(SystemExit):
        B.parse(['--layouts', 'kernel,bogus'])
    with pytest.raises(SystemExit):
        B.parse(['--duration', '0'])


def test_the_null_mode_runs_are_reported_beside_the_layouts():
    a = B.parse(['--null', '--layouts', 'distributed,kernel'])
    assert a.null and a.layouts == ['distributed', 'kernel']
    assert not B.parse([]).null
    res = {'distributed': B.ros_result(fake_summary('distributed', 1.5, 1.8)),
           'null_distributed': B.ros_result(fake_summary('distributed', 4.0, 9.0))}
    rep = B.assemble(res, 50.0, {'nproc': 2})
    assert rep['null_distributed_loop_rtf'] == 9.0 and rep['distributed_loop_rtf'] == 1.8
    assert rep['null_composed_loop_rtf'] is None
    assert 'null_distributed' in B.format_table(rep)


def test_layout_ratios_against_the_kernel():
    res = {'spacecraft': B.ros_result(fake_summary('spacecraft', 2.0, 2.5)),    # 25 s / 20 s
           'composed': dict(B.ros_result(fake_summary('composed', 1.0, 1.0)), status='failed'),
           'kernel': B.kernel_result(50.0, 500, 2.5, 10.0, 12.0, 1)}          # 12.5 s / 10 s
    rep = B.assemble(res, 50.0, {})
    assert rep['wall_over_kernel'] == {'spacecraft': {'total': 2.0, 'loop': 2.0}}
    assert 'spacecraft 2.00x / 2.00x' in B.format_table(rep)
    del res['kernel']                                   # nothing to compare with
    assert 'wall_over_kernel' not in B.assemble(res, 50.0, {})


def test_alternate_swaps_the_first_side_every_round():
    order = []

    def run(side):
        order.append(side)
        return {'loop_rtf': {'tree': 40.0, 'baseline': 10.0}[side] + len(order), 'cpu_s': 1.0}
    rounds = B.alternate(run, 3)
    assert order == ['tree', 'baseline', 'baseline', 'tree', 'tree', 'baseline']
    c = B.compare(rounds, 'HEAD~1', 'a' * 40)
    assert c['tree_loop_rtf'] == [41.0, 44.0, 45.0] and c['baseline_loop_rtf'] == [12.0, 13.0, 16.0]
    assert c['tree_median_loop_rtf'] == 44.0 and c['baseline_median_loop_rtf'] == 13.0
    assert c['ratio'] == round(44.0 / 13.0, 3)
    assert c['ratio_per_round'] == [round(41 / 12, 3), round(44 / 13, 3), round(45 / 16, 3)]
    text = '\n'.join(B.format_comparison(c))
    assert 'HEAD~1 (aaaaaaaaaaaa): 3 alternating rounds' in text and 'ratio this tree / baseline: 3.38x' in text
    assert B._median([3.0, 1.0]) == 2.0 and B._median([]) is None


def test_clean_env_drops_this_tree(tmp_path):
    repo = tmp_path / 'repo'
    env = {'PATH': f'{repo}/.venv/bin:/usr/bin:{repo}/ros_ws/install/bin:{repo}2/bin', 'HOME': '/root',
           'AMENT_PREFIX_PATH': f'{repo}/.venv', 'PYTHONPATH': f'{repo}/x', 'GW_REPO': str(repo),
           'NUMBA_CACHE_DIR': f'{repo}/.cache/numba', 'LD_LIBRARY_PATH': f'{repo}/lib',
           '_ROS_WHEELS_BOOTSTRAP_COMPLETE': '1'}
    out = B.clean_env(env, repo)
    assert out == {'PATH': f'/usr/bin:{repo}2/bin', 'HOME': '/root'}     # another tree's stays


def test_baseline_options_are_checked(tmp_path, capsys):
    with pytest.raises(SystemExit):
        B.parse(['--baseline', 'HEAD', '--baseline-dir', str(tmp_path)])
    with pytest.raises(SystemExit):
        B.parse(['--baseline-dir', str(tmp_path)])                 # not a gw-pointing tree
    with pytest.raises(SystemExit):
        B.parse(['--baseline', 'HEAD', '--repeat', '0'])
    assert 'not a gw-pointing tree' in capsys.readouterr().err
    a = B.parse(['--baseline', 'HEAD~2', '--repeat', '5', '--layouts', 'kernel'])
    assert a.baseline == 'HEAD~2' and a.repeat == 5 and a.baseline_dir is None


def test_export_revision_refuses_what_is_not_a_commit(tmp_path):
    import subprocess
    subprocess.run(['git', 'init', '-q', str(tmp_path)], check=True)
    with pytest.raises(ValueError, match='is not a commit'):
        B.export_revision(tmp_path, 'no-such-rev', quiet=True)
