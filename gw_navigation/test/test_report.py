"""The report of a run (gw_navigation.evaluation.report) and the evaluation's machinery
(analysis.run_metrics' workers, progress and series cache): the enlarged views zoom in value,
Fig. 11 shows the loop after its transient and leaves out the Nyquist bin (the zero of the
sampled rigid body under zero-order-held torques), every estimator and every bench is drawn
distinguishably, the figures and report.md say µrad only, a replay is labelled as what ran
(open loop, the recorded loop's control error, its own real-time factor), key_results reads
full and partial summaries, progress lines are printed and suppressed with quiet, and the
numbers do not depend on the worker processes.

A real run directory is made once (module fixture): the numeric kernel's records of a 30 s
paper run of spacecraft A, written as a bag, with a summary.json like gw_run's."""
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from gw_navigation.estimators import ESTIMATORS
from gw_navigation.evaluation import analysis as A, report as R

DUR_S = 30.0


def wxyz(rot: Rotation) -> np.ndarray:
    x = rot.as_quat()
    return np.c_[x[:, 3], x[:, :3]]


# ----------------------------------------------------------------------------- fixtures
@pytest.fixture(scope='module')
def run_dir(tmp_path_factory):
    """RUN/bag and RUN/summary.json of a 30 s paper run of SC A (kernel records)."""
    from gw_dynamics.bag.codec import codec_for
    from gw_dynamics.bag.shards import ShardWriter, merge_shards
    from gw_dynamics.runner.kernel import Kernel
    from gw_navigation.evaluation import monte_carlo as M
    d = tmp_path_factory.mktemp('run')
    over = d / 'overrides.yaml'
    over.write_text(yaml.safe_dump({'/**': {'ros__parameters': {
        'sim': {'duration_s': DUR_S, 'seed': 5}}}}))
    files = M.param_files('paper') + [over]
    k = Kernel(files, {'run.dir': '', 'run.record': False}, ['a'])
    shard = ShardWriter(d / '.shards' / 'kernel.mcap', '/kernel')
    counts: dict = {}
    seen = set()
    from gw_dynamics.framework import registry
    frame_ids = {}                              # output topic (relative) -> its header frame
    for role in registry.roles():
        try:
            cls = registry.module_class(role)
        except Exception:  # noqa: BLE001 - a role without a module (the recorder)
            continue
        frame_ids.update({p.topic: p.frame_id for p in getattr(cls, 'OUTPUTS', ())})

    def record(topic, t_ns, arr, typ):
        if topic not in seen:
            shard.add_topic(topic, typ)
            seen.add(topic)
        rel = topic.split('/', 2)[2] if topic.startswith('/sc_') else topic.lstrip('/')
        shard.write(topic, t_ns, codec_for(typ).encode(t_ns, arr, frame_ids.get(rel, '')))
        counts[topic] = counts.get(topic, 0) + 1
    k.run_loop(None, record)
    shard.close()
    merge_shards([d / '.shards' / 'kernel.mcap'], d / 'bag')
    shutil.rmtree(d / '.shards')
    n = k.run.clock.n_steps
    summary = {
        'status': 'ok', 'errors': [], 'warnings': [], 'scenario': 'paper', 'seed': 5,
        'layout': 'kernel', 'param_files': [str(f) for f in files],
        'step_ns': k.run.clock.step_ns, 'n_steps': n, 'steps_done': n, 'sim_s': DUR_S,
        'wall_s': 12.5, 'loop_wall_s': 10.0, 'real_time_factor': 2.4,
        'loop_real_time_factor': 3.0, 'spacecraft': ['a'],
        'bag': {'bag': 'bag', 'message_count': sum(counts.values()),
                'topics': {t: {'type': '', 'published': c, 'recorded': c}
                           for t, c in sorted(counts.items())},
                'lost': {}, 'truncated_shards': [], 'shards': 1},
        'metrics': {}}
    (d / 'summary.json').write_text(json.dumps(summary, indent=1))
    return d


@pytest.fixture(scope='module')
def reported(run_dir, tmp_path_factory):
    """The fixture run with its metrics (as gw_run computes them) and its report, both
    with their progress lines (captured)."""
    import contextlib
    import io
    d = tmp_path_factory.mktemp('reported') / 'run'
    shutil.copytree(run_dir, d)
    s = json.loads((d / 'summary.json').read_text())
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        m = A.run_metrics(d, s, workers=1)
        if 'links' in m:
            s['links'] = m.pop('links')
        s['metrics'] = m
        (d / 'summary.json').write_text(json.dumps(s, indent=1))
        metrics_progress = err.getvalue()
        rep = R.make_report(d, workers=1)
    return {'dir': d, 'summary': json.loads((d / 'summary.json').read_text()),
            'report': rep.read_text(), 'metrics_progress': metrics_progress,
            'report_progress': err.getvalue()[len(metrics_progress):]}


def synthetic_series(n=6000, dt=0.1, sigma_m=5e-6, sigma_e=1e-7, estimator='mekf', seed=3):
    """A settled loop: the truth wanders by ~0.2 µrad about the reference, the star tracker
    measures it with 5 µrad noise, the estimate follows it within 0.1 µrad; a 20 µrad
    start-up transient in the first 100 s."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * dt
    q_ref = Rotation.from_rotvec(np.c_[1e-3 * np.sin(t / 900), 2e-3 * np.cos(t / 700), t * 1e-5])
    dev = np.c_[2e-7 * np.sin(t / 40), 1.5e-7 * np.cos(t / 55), 1e-7 * np.sin(t / 30 + 1)]
    dev += 2e-5 * np.exp(-t / 20)[:, None] * np.array([1.0, -0.7, 0.5])
    q_true = q_ref * Rotation.from_rotvec(dev)
    q_meas = q_true * Rotation.from_rotvec(rng.normal(0, sigma_m, (n, 3)))
    walk = np.cumsum(rng.normal(0, sigma_e / 20, (n, 3)), axis=0)
    walk = sigma_e * walk / np.abs(walk).max()
    q_est = q_true * Rotation.from_rotvec(walk)
    return A.Series(t_s=t, q_true=wxyz(q_true), q_meas=wxyz(q_meas), st_valid=np.ones(n, bool),
                    q_est=wxyz(q_est), est_valid=np.ones(n, bool), q_ref=wxyz(q_ref),
                    p_att=np.broadcast_to(np.eye(3) * sigma_e ** 2, (n, 3, 3)).copy(),
                    alpha_true=np.zeros(n), alpha_ref=np.zeros(n), estimator=ESTIMATORS[estimator])


@pytest.fixture
def texts(monkeypatch):
    """Every text of every figure saved while the test runs (titles, axis labels, legend
    entries, free texts), per file name."""
    import matplotlib
    matplotlib.use('Agg')
    from matplotlib.figure import Figure
    seen: dict = {}
    orig = Figure.savefig

    def savefig(self, path, *a, **kw):
        out = [t.get_text() for t in self.texts]
        for ax in self.axes:
            out += [ax.get_title(), ax.get_xlabel(), ax.get_ylabel()]
            out += [t.get_text() for t in ax.texts]
            leg = ax.get_legend()
            if leg is not None:
                out += [t.get_text() for t in leg.get_texts()]
            out += [tl.get_text() for tl in ax.get_yticklabels()]
        seen[Path(path).name] = out
        return orig(self, path, *a, **kw)
    monkeypatch.setattr(Figure, 'savefig', savefig)
    return seen


# ----------------------------------------------------------------------------- Figs 9 and 10
def test_zoom_ylim_is_the_robust_spread_of_what_it_is_given():
    x = np.r_[np.linspace(-1.0, 1.0, 1000), 50.0]            # one outlier, ignored
    lo, hi = R.zoom_ylim(x)
    assert -1.8 < lo < -1.0 and 1.0 < hi < 1.8
    lo, hi = R.zoom_ylim(np.full(10, 3.0))                    # constant: a small span about it
    assert lo < 3.0 < hi and hi - lo < 1e-3
    assert R.zoom_ylim(np.array([np.nan])) is None and R.zoom_ylim() is None


def test_fig9_enlarged_view_zooms_in_value_on_the_truth_and_the_estimate(tmp_path, texts):
    s = synthetic_series()
    lim = R.fig_attitude(s, 'a', tmp_path / 'f9.png')
    assert (tmp_path / 'f9.png').stat().st_size > 10_000
    z = R._zoom_window(s.t_s, 30.0)
    true = A.rotvec_errors(s.q_ref, s.q_true)[z] * 1e6
    est = A.rotvec_errors(s.q_ref, s.q_est)[z] * 1e6
    meas = A.rotvec_errors(s.q_ref, s.q_meas) * 1e6
    for i, axis in enumerate('xyz'):
        lo, hi = lim[axis]
        assert lo <= est[:, i].min() and est[:, i].max() <= hi          # covers the estimate
        assert lo <= true[:, i].min() and true[:, i].max() <= hi        # and the truth
        full = meas[:, i].max() - meas[:, i].min()
        assert hi - lo < full / 20                                       # far narrower
    t = ' '.join(texts['f9.png'])
    assert 'enlarged view, in time and in value' in t and 'off scale' in t
    assert 'estimated (mekf)' in t


def test_fig10_enlarged_view_zooms_in_value_on_the_estimation_error(tmp_path):
    s = synthetic_series()
    lim = R.fig_errors(s, 'a', tmp_path / 'f10.png')
    z = R._zoom_window(s.t_s, 60.0)
    ee = A.rotvec_errors(s.q_true, s.q_est)[z] * 1e6
    em = A.rotvec_errors(s.q_true, s.q_meas) * 1e6
    for i, axis in enumerate('xyz'):
        lo, hi = lim[axis]
        inside = (ee[:, i] >= lo) & (ee[:, i] <= hi)
        assert inside.mean() > 0.99
        assert hi - lo < (em[:, i].max() - em[:, i].min()) / 20


def test_figure_legends_name_the_estimator_that_ran(tmp_path, texts):
    s = synthetic_series(estimator='st_kf')
    R.fig_errors(s, 'a', tmp_path / 'e.png')
    R.fig_attitude(s, 'a', tmp_path / 'a.png', replay=True)
    R.fig_control(s, None, 'a', 100.0, tmp_path / 'c.png')
    assert 'estimation error (st_kf)' in texts['e.png']
    assert 'estimated (st_kf, replayed open loop)' in texts['a.png']
    assert 'estimate-fed (st_kf)' in texts['c.png']
    for name in texts:
        assert not any('MEKF' in x for x in texts[name])


# ----------------------------------------------------------------------------- Fig 11
def test_fig11_shows_the_settled_loop_on_its_own_scale(tmp_path, texts):
    s = synthetic_series()
    lim = R.fig_control(s, None, 'a', 100.0, tmp_path / 'f11.png')
    ctrl = A.rotvec_errors(s.q_ref, s.q_true) * 1e6
    after = ctrl[s.t_s >= 100.0]
    for i, axis in enumerate('xyz'):
        lo, hi = lim[axis]
        assert lo <= after[:, i].min() and after[:, i].max() <= hi
        assert hi - lo < (ctrl[:, i].max() - ctrl[:, i].min()) / 10     # the transient's range
    t = ' '.join(texts['f11.png'])
    assert 'whole run' in t and 'after settling' in t and 'Nyquist' in t and 'ZOH' in t


def test_the_fall_at_nyquist_is_the_zoh_zero_of_the_sampled_rigid_body():
    """A rigid body (1/s^2) in a closed loop, every torque (the control's and a white
    disturbance) held over each 0.1 s step as the plant holds them, its attitude sampled at
    the step rate: the ZOH equivalent T^2/2 (z + 1)/(z - 1)^2 has its zero at z = -1, the
    Nyquist frequency, so the ASD falls as |cos(pi f / f_s)| towards 5 Hz (Fig. 11's fall to
    ~1e-16). Divided by that factor the spectrum is the smooth 1/sin^2(pi f / f_s) of the
    sampled double integrator, without it not. The figure's spectrum leaves the Nyquist
    bin out."""
    fs, n = 10.0, 2 ** 16
    T = 1 / fs
    w = np.random.default_rng(1).normal(size=n)
    theta, omega = np.zeros(n), 0.0
    for k in range(n - 1):                     # exact sampling of 1/s^2 under a ZOH torque
        u = -0.09 * theta[k] - 0.42 * omega + w[k]
        theta[k + 1] = theta[k] + omega * T + u * T * T / 2
        omega += u * T
    f, asd = A.psd(theta[:, None], fs)
    assert f[-1] == fs / 2
    mid = asd[np.argmin(np.abs(f - 2.5)), 0]
    assert asd[-1, 0] < 1e-3 * mid and asd[-2, 0] < 1e-2 * mid           # the fall
    top = (f > 2.0) & (f < 4.95)
    smooth = 1 / np.sin(np.pi * f[top] / fs) ** 2
    corrected = asd[top, 0] / np.abs(np.cos(np.pi * f[top] / fs)) / smooth
    raw = asd[top, 0] / smooth
    assert corrected.max() / corrected.min() < 2.5                    # the cos factor explains it
    assert raw.max() / raw.min() > 20
    f2, _ = R._asd_below_nyquist(theta[:, None], fs)
    assert f2[-1] < fs / 2 and f2[0] > 0


# ----------------------------------------------------------------------------- estimators, PAA
def test_every_estimator_is_drawn_and_a_coinciding_one_is_said(tmp_path, texts):
    s = synthetic_series()
    n = len(s.t_s)
    noisy = wxyz(Rotation.from_quat(np.c_[s.q_true[:, 1:], s.q_true[:, :1]])
                 * Rotation.from_rotvec(np.random.default_rng(2).normal(0, 5e-7, (n, 3))))
    reps = {'small_angle': (s.q_est.copy(), s.est_valid),               # = the running one
            'st_kf': (noisy, s.est_valid), 'star_tracker': (s.q_meas, s.st_valid)}
    dev = R.fig_estimators(s, reps, 'a', 100.0, tmp_path / 'est.png')
    assert set(dev) == {'small_angle', 'st_kf', 'star_tracker'}
    assert dev['small_angle'] < 1e-9 and dev['st_kf'] > 0.5
    legend = ' '.join(texts['est.png'])
    assert 'mekf (in the loop)' in legend and '(= mekf within' in legend
    assert all(name in legend for name in reps)
    # the styles: one per estimator, none the running one's band
    styles = {k: (v.get('color'), v.get('marker')) for k, v in R.EST_STYLE.items()}
    assert len(set(styles.values())) == len(styles)


def test_paa_figure_draws_the_six_benches_per_arm(tmp_path, texts):
    t = np.arange(400) * 10.0
    base = {'a': (2.004e-6, 2.005e-6, 1.7e-6, -1.7e-6), 'b': (1.98e-6, 2.004e-6, -3.4e-6, -1.7e-6),
            'c': (2.005e-6, 1.98e-6, 1.7e-6, 3.4e-6)}
    data = {sc: (t, np.c_[v[0] + 1e-12 * t, v[1] - 1e-12 * t], np.c_[v[2] + 5e-13 * t, v[3] - 5e-13 * t])
            for sc, v in base.items()}
    assert R.fig_paa_run(None, ['a', 'b', 'c'], 0.1, tmp_path / 'paa.png', data=data)
    legend = [x for x in texts['paa.png'] if 'µrad at t' in x]
    assert sorted(x.split(':')[0] for x in legend) == sorted(
        ['A1', 'B2', 'B1', 'C2', 'C1', 'A2'] * 2)                      # in-plane and out-of-plane
    assert not R.fig_paa_run(None, ['a'], 0.1, tmp_path / 'none.png', data={})


# ----------------------------------------------------------------------------- the report
def test_report_of_a_run_says_urad_only_and_in_the_loop(reported, texts):
    text = reported['report']
    assert 'urad' not in text
    assert '| A | **mekf** (in the loop) | ē_e [rad] |' in text
    assert 'estimate-fed (mekf)' in text and 'measurement-fed (star_tracker)' in text
    assert 'real-time factor 2.4x overall, 3.0x in the stepping loop' in text
    assert 'Nyquist' in text
    for f in ('fig9_attitude_a.png', 'fig10_errors_a.png', 'fig11_control_a.png',
              'estimators_a.png', 'paa_run.png'):
        assert (reported['dir'] / 'report' / f).stat().st_size > 10_000
        assert f'({f})' in text


def test_figures_say_urad_only(reported, texts):
    rep = R.make_report(reported['dir'], quiet=True, workers=1)
    assert rep.is_file() and len(texts) >= 5
    for name, t in texts.items():
        joined = ' '.join(t)
        assert 'urad' not in joined and 'sqrt(Hz)' not in joined, name
    assert any('µrad' in x for x in texts['fig9_attitude_a.png'])


def test_progress_lines_and_quiet(reported, run_dir, tmp_path, capsys):
    m = reported['metrics_progress'].splitlines()
    assert m and all(line.startswith('[metrics ') for line in m)
    joined = '\n'.join(m)
    assert 'SC A: reading its topics' in joined and 'replaying the baselines' in joined
    assert 'companion loop star_tracker' in joined and joined.endswith('metrics done')
    r = reported['report_progress'].splitlines()
    assert r and all(line.startswith('[report ') for line in r)
    assert 'SC A: Figs 9-11, estimators (series from the cache)' in '\n'.join(r)
    assert r[-1].startswith('[report') and 'report done' in r[-1]
    # elapsed seconds in every line: [label   12.3 s]
    assert all(float(line.split(']')[0].split()[-2]) >= 0 for line in m + r)
    d = tmp_path / 'q'
    shutil.copytree(reported['dir'], d)
    capsys.readouterr()
    R.make_report(d, quiet=True, workers=1)
    s = json.loads((d / 'summary.json').read_text())
    A.run_metrics(d, s, quiet=True, workers=1, loops=False)
    assert capsys.readouterr().err == ''


def test_the_report_reads_the_bag_when_the_cache_is_of_another_bag(reported, tmp_path, capsys):
    d = tmp_path / 'other'
    shutil.copytree(reported['dir'], d)
    f = d / 'bag' / 'bag_0.mcap'
    f.write_bytes(f.read_bytes())                     # rewritten: another mtime
    R.make_report(d, workers=1)
    err = capsys.readouterr().err
    assert 'SC A: reading its series from the bag' in err
    assert A.load_series_cache(d, 'a', d / 'bag') is None
    cached = A.load_series_cache(reported['dir'], 'a', reported['dir'] / 'bag')
    s = A.spacecraft_series(reported['dir'] / 'bag', 'a', 0.1)
    for k in A.SERIES_FIELDS:
        assert np.array_equal(getattr(cached[0], k), getattr(s, k)), k


def test_the_numbers_do_not_depend_on_the_workers(reported):
    s = reported['summary']
    again = A.run_metrics(reported['dir'], dict(s, metrics={}), quiet=True, workers=2)
    again.pop('links', None)
    first = json.loads(json.dumps(s['metrics']))
    for m in (again, first):
        for lp in m['loops'].values():
            lp.pop('wall_s')                          # the companion kernel's wall time
    assert json.dumps(again, sort_keys=True) == json.dumps(first, sort_keys=True)


def test_a_replay_report_says_what_ran(reported, tmp_path, texts):
    """A replay's summary (kind: replay, gw_replay's fields): its estimator was replayed
    open loop on the recorded inputs, its control error is the recorded run's loop with the
    recorded estimator's name, its real-time factor its own."""
    d = tmp_path / 'rp'
    shutil.copytree(reported['dir'], d)
    for f in d.glob('loop_*.npz'):
        f.unlink()
    s = json.loads((d / 'summary.json').read_text())
    s.update(kind='replay', scenario='replay of paper (navigation)', layout='replay',
             nodes=['/sc_a/navigation'], source_run=str(reported['dir']), identical=False,
             wall_s=7.0, loop_wall_s=5.0, real_time_factor=4.286)
    s.pop('loop_real_time_factor')
    rec = json.loads(json.dumps(s['metrics']))
    s['metrics'].pop('loops')
    s['metrics']['spacecraft']['a']['estimator_name'] = 'st_kf'    # as if replayed with st_kf
    s['metrics_recorded'] = rec
    (d / 'summary.json').write_text(json.dumps(s))
    text = R.make_report(d, quiet=True, workers=1).read_text()
    assert '# gw-pointing replay report' in text
    assert '| A | **st_kf** (replayed open loop on the recorded inputs) | ē_e [rad] |' in text
    assert '(in the loop)' not in text and 'estimate-fed' not in text
    assert '| A | recorded loop (mekf, as recorded) |' in text
    assert 'control error of the **recorded run\'s loop** (closed by mekf)' in text
    assert 'replayed 30.0 s in 7.0 s wall (real-time factor 4.286x overall, 6.0x in the stepping loop)' in text
    assert '**open loop**' in text and 'urad' not in text
    assert 'recorded loop (mekf, as recorded)' in texts['fig11_control_a.png']
    assert not any('estimate-fed' in x for x in texts['fig11_control_a.png'])
    assert 'st_kf (replayed open loop)' in texts['estimators_a.png'] or any(
        'replayed open loop' in x for x in texts['estimators_a.png'])
    lines = R.key_results(s)
    assert any('st_kf (replayed open loop on the recorded inputs)' in x for x in lines)
    assert any('recorded loop (mekf, as recorded)' in x for x in lines)


def test_replay_labels_of_a_spacecraft_not_replayed_and_without_metrics_recorded():
    s = {'kind': 'replay', 'nodes': ['/sc_a/navigation'], 'metrics': {'spacecraft': {
        'a': {'estimator_name': 'st_kf'}, 'b': {'estimator_name': 'mekf'}}}}
    a, b = R.run_labels(s, 'a', 'st_kf'), R.run_labels(s, 'b', 'mekf')
    assert a['replay'] and a['where'] == 'replayed open loop on the recorded inputs'
    assert a['loop'] == 'recorded loop (the recorded estimator, as recorded)'
    assert not b['replay'] and b['where'] == 'in the loop, as recorded'
    assert b['loop'] == 'recorded loop (mekf, as recorded)'      # b's navigation is the recording's
    s['nodes'].append('/sc_a/plant')
    assert R.run_labels(s, 'a', 'st_kf')['loop'].startswith('replayed plant on the recorded commands')
    run = {'metrics': {}}
    assert R.run_labels(run, 'a', 'mekf') == {'replay': False, 'where': 'in the loop',
                                              'loop': 'estimate-fed (mekf)'}


# ----------------------------------------------------------------------------- key_results
def test_key_results_of_a_full_summary(reported):
    s = reported['summary']
    lines = R.key_results(s)
    text = '\n'.join(lines)
    m = s['metrics']['spacecraft']['a']
    assert lines[0].startswith('key results (estimators after 15 s, control after 15 s)')
    row = next(x for x in lines if x.startswith('SC A mekf (in the loop): '))
    assert f'ē_m {m["e_m_rad"][0] * 1e6:#.3g}/' in row
    assert f'ē_e {m["e_e_rad"][0] * 1e6:#.3g}/' in row
    assert 'ERR ' + '/'.join(f'{100 * e:.2f}' for e in m['err']) + ' %' in row
    assert f'NEES {m["nees_attitude"]["mean"]:.2f} (3 dof; 95 % band' in text
    assert 'control error rms ' in text and ', estimate-fed (mekf); ' in text
    assert text.count('µrad, measurement-fed (star_tracker)') == 1
    n = s['bag']['message_count']
    assert f'messages: {n} recorded of {n} published; lost: none' in text
    assert 'urad' not in text and 'µrad' in text


@pytest.mark.parametrize('summary,expect', [
    ({}, 'metrics: none in the summary'),
    ({'metrics': {'error': 'RuntimeError: boom'}}, 'metrics: not computed (RuntimeError: boom)'),
    ({'metrics': {'spacecraft': {'a': {'e_m_rad': [5e-6, None, float('nan')]}}}},
     'SC A ? (in the loop): ē_m 5.00/—/— µrad'),
    ({'metrics': {'spacecraft': {'a': {'e_e_rad': 'garbage', 'nees_attitude': {'mean': 2.0}}}}},
     'NEES 2.00'),
    ({'metrics': {'spacecraft': {'a': None}}, 'bag': {'error': 'OSError: disk full'}},
     'messages: no bag (OSError: disk full)'),
    ({'bag': {'topics': {'/x': {'published': 10, 'recorded': 7}, '/y': {'published': None,
                                                                       'recorded': 3}},
              'lost': {'/x': 3}}},
     'messages: 10 recorded of 10 published (1 topic(s) with an unknown published count); lost: /x 3'),
    ('not a dict', 'key results: no summary'),
])
def test_key_results_of_partial_summaries_never_raise(summary, expect):
    lines = R.key_results(summary)
    assert any(expect in x for x in lines), lines


def test_key_results_units_follow_the_size():
    s = {'metrics': {'spacecraft': {'a': {'estimator_name': 'mekf', 'control_error': {
        'rms_rad': [0.355, 0.302, 2.0e-3]}}, 'b': {'estimator_name': 'mekf', 'control_error': {
            'rms_rad': [1.5, 2e-7, 3e-7]}}}}}
    lines = R.key_results(s)
    assert '  control error rms 355/302/2.00 mrad, estimate-fed (mekf)' in lines
    assert '  control error rms 1.50/2.00e-07/3.00e-07 rad, estimate-fed (mekf)' in lines


def test_key_results_of_a_malformed_entry_says_so_and_goes_on():
    s = {'metrics': {'spacecraft': {'a': {'nees_attitude': {'mean': 'x'}}}},
         'links': {'arms': {'A-B': {'acquired': True, 'established_s': 812.0, 'held': True}}}}
    lines = R.key_results(s)
    assert any('could not be read' in x for x in lines)
    assert 'link A-B: acquired at 812.0 s, held' in lines


# ----------------------------------------------------------------------------- workers
def test_run_tasks_in_workers_and_here_give_the_same_results_in_order():
    tasks = [(f't{i}', math.factorial, (i,), {}) for i in (12, 3, 7)]
    done = []
    here = A.run_tasks(tasks, workers=1, on_done=lambda k, v: done.append(k))
    there = A.run_tasks(tasks, workers=2)
    assert list(here) == list(there) == ['t12', 't3', 't7']
    assert here == there == {'t12': math.factorial(12), 't3': 6, 't7': 5040}
    assert done == ['t12', 't3', 't7']


def test_run_tasks_names_the_task_that_failed():
    with pytest.raises(A.TaskError, match=r'bad: ValueError: math domain error'):
        A.run_tasks([('ok', math.sqrt, (4.0,), {}), ('bad', math.sqrt, (-1.0,), {})], workers=2)


def test_progress_prints_a_line_per_phase_and_nothing_when_quiet(capsys):
    p = A.Progress('metrics')
    p('SC A: reading')
    q = A.Progress('metrics', quiet=True)
    q('nothing')
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith('[metrics ') and err[0].endswith('] SC A: reading')


# ----------------------------------------------------------------------------- replays
def test_estimators_replayed_side_by_side_are_those_replayed_alone(run_dir):
    """replay_estimators runs the estimators side by side on one read of the inputs (made
    once per step, read-only): each gives bit for bit what it gives alone, and the one that
    ran in the loop reproduces the recorded estimate."""
    from gw_dynamics.framework.params import load_node_params
    s = json.loads((run_dir / 'summary.json').read_text())
    p = load_node_params([Path(f) for f in s['param_files']], '/sc_a/navigation', {})
    bag = run_dir / 'bag'
    views = A.load_topics(bag, A.spacecraft_topics('a'), copy=False)
    copies = A.load_topics(bag, A.spacecraft_topics('a'))
    a, b = (A.spacecraft_series(bag, 'a', 0.1, data=d) for d in (views, copies))
    for k in A.SERIES_FIELDS:                       # the views read as the copies do
        assert np.array_equal(getattr(a, k), getattr(b, k)), k
    names = ['mekf', 'st_kf', 'small_angle', 'star_tracker']
    together = A.replay_estimators(bag, 'a', p, names, data=views)
    series = A.spacecraft_series(bag, 'a', 0.1, data=views)
    for name in names:
        alone = A.replay_estimators(bag, 'a', p, [name])[name]
        assert np.array_equal(together[name][0], alone[0]), name
        assert np.array_equal(together[name][1], alone[1]), name
    q, ok = together['mekf']
    assert np.array_equal(ok, series.est_valid)
    assert np.array_equal(q[ok], series.q_est[ok])


def test_run_tasks_ends_its_workers_when_interrupted():
    """An interruption (here: the caller's on_done raising KeyboardInterrupt after the
    first task) ends the workers still running: none is left behind."""
    import os
    import time

    def stop(key, val):
        raise KeyboardInterrupt
    tasks = [('quick', math.factorial, (5,), {}), ('slow', time.sleep, (60.0,), {}),
             ('slower', time.sleep, (60.0,), {})]
    t0 = time.monotonic()
    with pytest.raises(KeyboardInterrupt):
        A.run_tasks(tasks, workers=2, on_done=stop)
    assert time.monotonic() - t0 < 50
    import subprocess
    out = subprocess.run(['ps', '-eo', 'pid,ppid,args'], capture_output=True, text=True).stdout
    mine = [line for line in out.splitlines() if A.WORKER_CODE in line
            and line.split()[1] == str(os.getpid())]          # this test's own workers
    assert not mine, mine


def test_fault_timeline_and_table_say_what_the_fdir_did(tmp_path, texts):
    inj = [{'name': 'st', 'spacecraft': 'a', 'unit': 'star_tracker', 'kind': 'outage',
            'start_s': 100.0, 'end_s': 130.0, 'value': []},
           {'name': 't3', 'spacecraft': 'a', 'unit': 'thruster', 'kind': 'stuck_off',
            'start_s': 300.0, 'end_s': None, 'value': [], 'thruster': 3},
           {'name': 'g', 'spacecraft': 'b', 'unit': 'grs', 'kind': 'dropout', 'start_s': 50.0,
            'end_s': 60.0, 'value': [], 'test_mass': 2},
           {'name': 'p', 'spacecraft': 'a', 'unit': 'paam', 'kind': 'stuck', 'start_s': 500.0,
            'end_s': 520.0, 'value': [0.0, -2e-6], 'bench': 1}]
    per = [{'fault': inj[0], 'detected_s': 100.0, 'latency_s': 0.0, 'check': 'flagged_invalid',
            'recovered_s': 130.0, 'estimation_error': {'peak_rad': 5e-7, 'nominal_rad': 4e-7}},
           {'fault': inj[1], 'detected_s': 303.6, 'latency_s': 3.6, 'check': 'force_signature',
            'isolated_s': 303.6, 'recovered_s': 343.5,
            'estimation_error': {'peak_rad': 1.01e-5, 'nominal_rad': 2e-7},
            'pointing_error': {'peak_rad': 6.0e-6, 'nominal_rad': 9e-8}},
           {'fault': inj[3], 'detected_s': 500.3, 'latency_s': 0.3, 'check': 'command_response',
            'isolated_s': 500.3, 'recovered_s': 521.0, 'emission_error': {'peak_rad': 2.64e-6}},
           {'fault': inj[2], 'detected_s': None, 'latency_s': None, 'check': None,
            'recovered_s': None}]
    faults = {'injected': inj, 'per_fault': per,
              'unexpected': {'c': [{'t_s': 200.0, 'unit': 'thruster_7', 'kind': 'isolated',
                                    'check': 'force_signature'}]},
              'consequences': {'b': [{'t_s': 320.0, 'unit': 'laser_link_2', 'kind': 'detected',
                                      'check': 'beam_lost'}]}}
    t = np.arange(0, 400, 0.1)
    assert R.fig_faults(faults, {'a': (t, np.full(t.size, 3e-7))}, 400.0, tmp_path / 'f.png')
    labels = texts['f.png']
    assert 'A: thruster 3 stuck off' in labels and 'B: GRS TM2 dropout' in labels
    assert 'unexpected detection' in labels and 'attitude estimation error [µrad]' in labels
    assert 'consequence of a remote fault' in labels
    assert 'A: PAAM 1 stuck at (0, -2) µrad' in labels
    rows = R.faults_table(faults)
    assert len(rows) == 2 + 4 + 2
    assert '| A: thruster 3 stuck off | 300–end | force signature | 3.6 | 303.6 | 343.5 | ' \
        '10.1 (0.2) | 6 (0.09) |' in rows
    assert '| A: PAAM 1 stuck at (0, -2) µrad (its beam mispointed by 2.64 µrad) | 500–520 | ' \
        'command response | 0.3 | 500.3 | 521.0 |  |  |' in rows
    assert '**not detected**' in rows[5] and 'laser link 2 detected (a consequence' in rows[6]
    assert '**unexpected** thruster_7 isolated' in rows[7]
    assert all(r.count('|') == rows[0].count('|') for r in rows)
    assert not R.fig_faults({'per_fault': []}, {}, 400.0, tmp_path / 'none.png')


def test_the_restarts_table_says_what_became_of_each_killed_process():
    rows = R.restarts_table([
        {'node': '/sc_a/navigation', 'signal': 'SIGKILL', 'died_at_step': 263, 'life': 0,
         'restarted': True, 'restarted_as_life': 1, 'rebuilt_from_step': 200,
         'rejoined_at_step': 260, 'identical': 60, 'restart_wall_s': 5.11},
        {'node': '/sc_a/navigation', 'signal': 'SIGKILL', 'died_at_step': 280, 'life': 1,
         'restarted': False, 'why': 'killed again 1.7 s (simulated) after its restart'}])
    assert rows[2] == '| /sc_a/navigation | SIGKILL | 263 | yes | 200 | 260 | 60 | 5.11 |'
    assert rows[3].startswith('| /sc_a/navigation | SIGKILL | 280 | **no**: killed again 1.7 s')
