"""Navigation and pointing metrics of a run, computed from its bag (no middleware).

- ``e_m`` / ``e_e``: mean absolute measurement / estimation error per body axis (the rotation
  vector of q_true* (x) q, i.e. small error angles about x_b, y_b, z_b), after a settling
  time; ``err`` = (e_m - e_e) / e_m (eq 44), for the estimator that ran in the loop and for
  every baseline, re-run offline on the recorded sensor frames and commands (the estimators
  are deterministic cores: the same inputs give what they would have given live);
- attitude NEES of the running estimator against its published covariance, with the 95 %
  chi-square band for the effective number of independent samples;
- control error: the true pointing error rotvec(q_ref* (x) q_true) per axis (mean |.|, rms,
  its PSD for the figures) and the MOSA2 angle error.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import signal, stats

from gw_dynamics.bag.codec import codec_for
from gw_dynamics.bag.shards import bag_types, read_bag
from gw_dynamics.framework.constants import ARM_NAMES
from gw_dynamics.framework.module import quat

from gw_navigation.estimators import ESTIMATORS, make_estimator
from gw_navigation.navigation_module import command_of, samples_of

AXES = ('x', 'y', 'z')


def load_topics(bag: Path, topics: list[str]) -> dict[str, list]:
    """topic -> list of decoded records (bag order), for fast-encodable types."""
    types = bag_types(bag)
    want = {t for t in topics if t in types}
    codecs = {t: codec_for(types[t]) for t in want}
    out = {t: [] for t in want}
    for topic, _, data in read_bag(bag, want):
        out[topic].append(codecs[topic].decode(data)[2].copy())
    return out


def rotvec_errors(q_true: np.ndarray, q_other: np.ndarray) -> np.ndarray:
    """(n, 3) rotation vectors of q_true* (x) q_other, rows of (n, 4) quaternions."""
    w1, v1 = q_true[:, 0], q_true[:, 1:]
    w2, v2 = q_other[:, 0], q_other[:, 1:]
    w = w1 * w2 + np.einsum('ij,ij->i', v1, v2)
    v = w1[:, None] * v2 - w2[:, None] * v1 - np.cross(v1, v2)
    s = np.sign(w)
    s[s == 0] = 1
    w, v = w * s, v * s[:, None]
    n = np.linalg.norm(v, axis=1)
    ang = 2.0 * np.arctan2(n, w)
    with np.errstate(invalid='ignore', divide='ignore'):
        f = np.where(n > 1e-300, ang / n, 2.0)
    return v * f[:, None]


@dataclass
class Series:
    t_s: np.ndarray
    q_true: np.ndarray
    q_meas: np.ndarray
    st_valid: np.ndarray
    q_est: np.ndarray
    est_valid: np.ndarray
    q_ref: np.ndarray
    p_att: np.ndarray
    alpha_true: np.ndarray
    alpha_ref: np.ndarray
    estimator: int


def spacecraft_series(bag: Path, sc: str, step_s: float, max_steps: int | None = None) -> Series | None:
    ns = f'/sc_{sc}'
    topics = [f'{ns}/plant/truth', f'{ns}/sensors/frame', f'{ns}/navigation/solution']
    d = load_topics(bag, topics)
    if any(len(d.get(t, [])) == 0 for t in topics):
        return None
    n = min(len(d[t]) for t in topics)
    if max_steps is not None:
        n = min(n, max_steps)
    tr, fr, nv = (d[t][:n] for t in topics)
    return Series(
        t_s=np.array([int(r['step']) for r in tr]) * step_s,
        q_true=np.array([quat(r['q_bi']) for r in tr]),
        q_meas=np.array([quat(r['star_tracker']['q_bi_meas']) for r in fr]),
        st_valid=np.array([bool(r['star_tracker']['valid']) for r in fr]),
        q_est=np.array([quat(r['q_bi_est']) for r in nv]),
        est_valid=np.array([bool(r['valid']) for r in nv]),
        q_ref=np.array([quat(r['q_bi_ref']) for r in nv]),
        p_att=np.array([np.asarray(r['p_att_rad2']).reshape(3, 3) for r in nv]),
        alpha_true=np.array([float(r['alpha_mosa2_rad']) for r in tr]),
        alpha_ref=np.array([float(r['alpha_mosa2_ref_rad']) for r in nv]),
        estimator=int(nv[-1]['estimator']),
    )


def mean_abs(err: np.ndarray, mask: np.ndarray) -> list[float]:
    if not mask.any():
        return [float('nan')] * 3
    return [float(x) for x in np.abs(err[mask]).mean(axis=0)]


def nees_stats(err: np.ndarray, p: np.ndarray, mask: np.ndarray) -> dict:
    """Time-averaged attitude NEES and its 95 % band for the effective sample count (the
    series is autocorrelated: N_eff = N / (2 tau_int), tau_int from its autocorrelation)."""
    e, pp = err[mask], p[mask]
    ok = np.array([np.all(np.isfinite(x)) and np.linalg.det(x) > 0 for x in pp])
    e, pp = e[ok], pp[ok]
    if len(e) < 10:
        return {}
    nees = np.einsum('ij,ij->i', e, np.linalg.solve(pp, e[:, :, None])[:, :, 0])
    x = nees - nees.mean()
    ac = np.correlate(x, x, mode='full')[len(x) - 1:]
    ac = ac / ac[0] if ac[0] > 0 else ac
    cut = np.argmax(ac < 0.05) if np.any(ac < 0.05) else len(ac)
    tau = 0.5 + float(ac[1:cut].sum())
    n_eff = max(1.0, len(nees) / (2.0 * tau))
    lo = stats.chi2.ppf(0.025, 3 * n_eff) / n_eff
    hi = stats.chi2.ppf(0.975, 3 * n_eff) / n_eff
    m = float(nees.mean())
    return {'mean': m, 'dof': 3, 'n_samples': int(len(nees)), 'n_effective': round(n_eff, 1),
            'band_95': [float(lo), float(hi)], 'within_band': bool(lo <= m <= hi)}


BANDS_HZ = ((0.001, 0.01), (0.01, 0.1), (0.1, 1.0))


def band_rms(x: np.ndarray, fs: float, lo: float, hi: float) -> list[float]:
    """rms of each column of ``x`` within [lo, hi) Hz (integral of its Welch PSD)."""
    nper = min(len(x), 4096)
    f, p = signal.welch(x, fs=fs, nperseg=nper, axis=0)
    m = (f >= lo) & (f < hi)
    if m.sum() < 2:
        return [float('nan')] * x.shape[1]
    return [float(v) for v in np.sqrt(np.trapezoid(p[m], f[m], axis=0))]


def control_stats(err: np.ndarray, mask: np.ndarray, fs: float = 10.0) -> dict:
    """Statistics of a control error over ``mask``: mean |.|, rms, max, and the rms in the
    frequency bands of ``BANDS_HZ`` (low: disturbances and transients; mid: where the
    attitude sensor noise passes the loop; high: actuator noise)."""
    e = err[mask]
    if not len(e):
        return {}
    out = {'mean_abs_rad': [float(x) for x in np.abs(e).mean(axis=0)],
           'rms_rad': [float(x) for x in np.sqrt((e ** 2).mean(axis=0))],
           'max_abs_rad': [float(x) for x in np.abs(e).max(axis=0)]}
    if len(e) >= 256:
        out['band_rms_rad'] = {f'{lo:g}-{hi:g} Hz': band_rms(e, fs, lo, hi) for lo, hi in BANDS_HZ}
    return out


def psd(x: np.ndarray, fs: float, nperseg: int = 4096):
    """(f, ASD) of each column of ``x``: Welch, segments of ``nperseg`` samples (at most
    the series)."""
    f, p = signal.welch(x, fs=fs, nperseg=min(len(x), nperseg), axis=0)
    return f, np.sqrt(p)


def err_table(e_m, e_e) -> list[float]:
    return [float((m - e) / m) if m > 0 else float('nan') for m, e in zip(e_m, e_e)]


def spacecraft_metrics(s: Series, settle_s: float, control_settle_s: float | None = None) -> dict:
    mask = (s.t_s >= settle_s)
    cmask = s.t_s >= (settle_s if control_settle_s is None else control_settle_s)
    e_meas = rotvec_errors(s.q_true, s.q_meas)
    e_est = rotvec_errors(s.q_true, s.q_est)
    ctrl = rotvec_errors(s.q_ref, s.q_true)
    m_meas = mask & s.st_valid
    m_est = mask & s.est_valid
    e_m = mean_abs(e_meas, m_meas)
    e_e = mean_abs(e_est, m_est)
    return {
        'estimator': s.estimator,
        'settle_s': settle_s,
        'e_m_rad': e_m,
        'e_e_rad': e_e,
        'err': err_table(e_m, e_e),
        'nees_attitude': nees_stats(e_est, s.p_att, m_est),
        'control_settle_s': settle_s if control_settle_s is None else control_settle_s,
        'control_error': control_stats(ctrl, cmask & s.est_valid),
        'mosa2_control_error': control_stats(
            (s.alpha_true - s.alpha_ref)[:, None], cmask & s.est_valid) if len(s.alpha_true) else {},
    }


ESTIMATOR_NAMES = {v: k for k, v in ESTIMATORS.items()}
BASELINES = ('mekf', 'st_kf', 'small_angle', 'star_tracker')


def replay_estimators(bag: Path, sc: str, params: dict, names, eph=None,
                      max_steps: int | None = None) -> dict:
    """Re-run estimator cores offline on the recorded sensor frames and commands of one
    spacecraft: ``name -> (n, 4) q_est`` (identity rows where not yet valid) and ``name ->
    valid mask``. The estimators are deterministic functions of those inputs, so the one that
    ran in the loop is reproduced bit for bit (a check of the replay itself)."""
    ns = f'/sc_{sc}'
    d = load_topics(bag, [f'{ns}/sensors/frame', f'{ns}/dfacs/cmd', f'{ns}/navigation/solution'])
    frames, cmds, navs = (d.get(f'{ns}/{t}', []) for t in
                          ('sensors/frame', 'dfacs/cmd', 'navigation/solution'))
    n = min(len(frames), len(navs))
    if max_steps is not None:
        n = min(n, max_steps)
    step_ns = int(params['sim']['step_ns'])
    dt = step_ns * 1e-9
    if eph is None:
        from gw_dynamics.framework.module import RunInfo
        from gw_dynamics.models.orbits.core import ephemeris_for
        eph = ephemeris_for(params, RunInfo(params).clock, 'onboard.orbit')
    isc = 'abc'.index(sc)
    out = {}
    for name in names:
        est = make_estimator(params, dt, name)
        q = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
        ok = np.zeros(n, dtype=bool)
        log: list[str] = []
        for k in range(n):
            cmd = command_of(cmds[k - 1]) if 0 < k <= len(cmds) else None
            e = est.step(k, samples_of(frames[k]), cmd, eph.pos(isc, k * dt), log,
                         quat(navs[k]['q_bi_ref']))
            log.clear()
            if e is not None:
                q[k], ok[k] = e.q, True
        out[name] = (q, ok)
    return out


def baseline_metrics(s: Series, replays: dict, settle_s: float) -> dict:
    mask = s.t_s >= settle_s
    e_m = mean_abs(rotvec_errors(s.q_true, s.q_meas), mask & s.st_valid)
    res = {}
    for name, (q, ok) in replays.items():
        n = min(len(q), len(s.q_true))
        e = rotvec_errors(s.q_true[:n], q[:n])
        m = mask[:n] & ok[:n]
        e_e = mean_abs(e, m)
        res[name] = {'e_e_rad': e_e, 'err': err_table(e_m, e_e),
                     'max_abs_rad': [float(x) for x in np.abs(e[m]).max(axis=0)] if m.any() else []}
    return res


def companion_loop(files: list[Path], estimator: str, spacecraft: list[str], settle_s: float,
                   out_npz: Path | None = None) -> dict:
    """The same closed loop (same parameters and seed) with another estimator feeding DFACS,
    run by the numeric kernel (no middleware; it gives the nodes' data bit for bit): per
    spacecraft the control error statistics. ``estimator='star_tracker'`` is the
    measurement-fed loop of the paper's Fig. 11. The series go to ``out_npz`` for the report."""
    from gw_dynamics.runner.kernel import Kernel
    k = Kernel(files, {'run.dir': '', 'run.record': False, 'navigation.estimator': estimator},
               list(spacecraft))
    q_t = {sc: [] for sc in spacecraft}
    q_r = {sc: [] for sc in spacecraft}
    a_e = {sc: [] for sc in spacecraft}
    a_t = {sc: [] for sc in spacecraft}

    def rec(topic, t_ns, arr, typ):
        parts = topic.split('/')
        if len(parts) < 3 or not parts[1].startswith('sc_'):
            return
        sc = parts[1][3:]
        if topic.endswith('/plant/truth'):
            q_t[sc].append(quat(arr[0]['q_bi']))
            a_t[sc].append(float(arr[0]['alpha_mosa2_rad']))
        elif topic.endswith('/navigation/solution'):
            q_r[sc].append(quat(arr[0]['q_bi_ref']))
            a_e[sc].append(float(arr[0]['alpha_mosa2_ref_rad']))
    res = k.run_loop(None, rec)
    dt = k.run.clock.dt_s
    out = {'estimator': estimator, 'settle_s': settle_s, 'wall_s': round(res.wall_s, 3),
           'spacecraft': {}}
    arrays = {}
    for sc in spacecraft:
        n = min(len(q_t[sc]), len(q_r[sc]))
        t = np.arange(n) * dt
        ctrl = rotvec_errors(np.array(q_r[sc][:n]), np.array(q_t[sc][:n]))
        mosa = (np.array(a_t[sc][:n]) - np.array(a_e[sc][:n]))[:, None]
        mask = t >= settle_s
        out['spacecraft'][sc] = {'control_error': control_stats(ctrl, mask),
                                 'mosa2_control_error': control_stats(mosa, mask)}
        arrays[f'{sc}_control_error_rad'] = ctrl
        arrays[f'{sc}_mosa2_control_error_rad'] = mosa[:, 0]
        arrays['t_s'] = t
    if out_npz is not None:
        np.savez_compressed(out_npz, **arrays)
    return out


ACQ_STATES = ('IDLE', 'PRE_POINTING', 'SCANNING', 'STARING', 'CCD_ALIGN', 'ROUGH', 'FINE',
              'TRACKING', 'FAILED')


def _s(x) -> str:
    return x.decode() if isinstance(x, bytes) else str(x)


def link_metrics(bag: Path, spacecraft: list[str], step_s: float, tail_s: float = 100.0) -> dict:
    """Acquisition results per arm from the AcquisitionStatus events and the last
    ``tail_s`` of the sensor frames / arriving beams: for each end (spacecraft, bench) the
    sim time each state was first reached, the attempts, the final state; per arm
    ``acquired`` (both ends reached TRACKING), ``held`` (both still TRACKING at the end, never
    left it after reaching it), the time the link was established, and the residual pointing
    error at the end: the QPD angle of arrival (measured, |[lambda, eta]|) and the true
    pointing offset of the beam arriving at each end (emitter's error, from the link)."""
    topics = []
    for sc in spacecraft:
        ns = f'/sc_{sc}'
        topics += [f'{ns}/navigation/acquisition', f'{ns}/sensors/frame', f'{ns}/link/beams_in']
    d = load_topics(bag, topics)
    ends = {}
    last_step = 0
    for sc in spacecraft:
        for ev in d.get(f'/sc_{sc}/navigation/acquisition', []):
            arm = _s(ev['link'])
            key = (arm, sc, int(ev['bench']))
            e = ends.setdefault(key, {'spacecraft': sc, 'bench': int(ev['bench']),
                                      'role': 'transmitter' if int(ev['role']) == 0 else 'receiver',
                                      'stages_s': {}, 'events': []})
            t = int(ev['step']) * step_s
            name = _s(ev['state_name'])
            e['stages_s'].setdefault(name, round(t, 3))
            e['events'].append([round(t, 3), name, int(ev['attempt']), _s(ev['reason'])])
            e['final_state'] = name
            e['attempts'] = int(ev['attempt'])
        fr = d.get(f'/sc_{sc}/sensors/frame', [])
        if fr:
            last_step = max(last_step, int(fr[-1]['step']))
    n_tail = max(1, int(round(tail_s / step_s)))
    out = {}
    for arm in ARM_NAMES:
        mine = {k: v for k, v in ends.items() if k[0] == arm}
        if not mine:
            continue
        res_ends = []
        for (_, sc, bench), e in sorted(mine.items()):
            fr = d.get(f'/sc_{sc}/sensors/frame', [])[-n_tail:]
            bi = d.get(f'/sc_{sc}/link/beams_in', [])[-n_tail:]
            i = bench - 1
            qpd = [math.hypot(float(f['qpd']['lambda_rad'][i]), float(f['qpd']['eta_rad'][i]))
                   for f in fr if f['qpd']['detected'][i]]
            off = [float(b['bench'][i]['offset_rad']) for b in bi if b['bench'][i]['present']]
            ev = e.pop('events')
            t_track = e['stages_s'].get('TRACKING')
            left = t_track is not None and any(t >= t_track and n != 'TRACKING' for t, n, _, _ in ev)
            e['held'] = bool(t_track is not None and not left and e.get('final_state') == 'TRACKING')
            e['qpd_residual_rad'] = float(np.mean(qpd)) if qpd else None
            e['qpd_detected_fraction'] = round(len(qpd) / max(1, len(fr)), 4)
            e['arriving_offset_rad'] = float(np.mean(off)) if off else None
            e['transitions'] = ev
            res_ends.append(e)
        acquired = all('TRACKING' in e['stages_s'] for e in res_ends) and len(res_ends) == 2
        out[arm] = {
            'acquired': acquired,
            'held': acquired and all(e['held'] for e in res_ends),
            'established_s': max(e['stages_s']['TRACKING'] for e in res_ends) if acquired else None,
            'ends': res_ends,
        }
    return {'end_s': round(last_step * step_s, 3), 'arms': out}


def settle_times(launcher_params: dict, sim_s: float) -> tuple[float, float]:
    """(estimator, control) settling times of a run of ``sim_s`` seconds, from the launcher's
    parameters: ``scenario.metrics.settle_s`` (default min(100 s, 10 % of the run)) and
    ``scenario.metrics.control_settle_s`` (default the former), each at most half the run."""
    from gw_dynamics.framework.params import get_float
    settle = get_float(launcher_params, 'scenario.metrics.settle_s', min(100.0, 0.1 * sim_s), min=0.0)
    settle = min(settle, 0.5 * sim_s)
    c_settle = get_float(launcher_params, 'scenario.metrics.control_settle_s', settle, min=0.0)
    return settle, min(c_settle, 0.5 * sim_s)


def run_metrics(run_dir: Path, summary: dict, baselines: bool | None = None, loops: bool = True,
                max_steps: int | None = None, bag: Path | None = None) -> dict:
    """Metrics of a finished run (called by gw_run at the end, from the bag): per spacecraft
    the running estimator's e_m / e_e / ERR, NEES and control error, every other estimator
    replayed offline on the same recorded inputs (``baselines``; default: the scenario's
    ``scenario.metrics.baselines``), the companion loops of ``scenario.compare_loops`` and the
    acquisition results.

    Statistics start after ``scenario.metrics.settle_s`` (default min(100 s, 10 % of the
    run)); the control error after ``scenario.metrics.control_settle_s`` (default the same),
    since the loop's own transient (the solar-pressure torque taken up by the integrator)
    lasts longer than the estimator's.

    ``loops`` False skips the companion loops; ``max_steps`` limits the statistics to the
    first steps and ``bag`` reads another bag than RUN_DIR/bag (replay compares a replay
    with the part of the original run it replayed)."""
    from gw_dynamics.framework.params import get_bool, get_str_list, load_node_params
    bag = Path(bag) if bag is not None else Path(run_dir) / 'bag'
    step_s = summary['step_ns'] / 1e9
    files = [Path(f) for f in summary.get('param_files', []) if Path(f).is_file()]
    lp = load_node_params(files, '/launcher', {}) if files else {}
    settle, c_settle = settle_times(lp, float(summary['sim_s']))
    if baselines is None:
        baselines = get_bool(lp, 'scenario.metrics.baselines', True)
    out = {'settle_s': settle, 'control_settle_s': c_settle, 'spacecraft': {}}
    eph = None
    for sc in summary.get('spacecraft', []):
        s = spacecraft_series(bag, sc, step_s, max_steps)
        if s is None:
            continue
        m = spacecraft_metrics(s, settle, c_settle)
        m['estimator_name'] = ESTIMATOR_NAMES.get(s.estimator, str(s.estimator))
        if baselines and files:
            p = load_node_params(files, f'/sc_{sc}/navigation', {})
            if eph is None:
                from gw_dynamics.framework.module import RunInfo
                from gw_dynamics.models.orbits.core import ephemeris_for
                eph = ephemeris_for(p, RunInfo(p).clock, 'onboard.orbit')
            names = [b for b in BASELINES if b != m['estimator_name']]
            reps = replay_estimators(bag, sc, p, names, eph, max_steps)
            m['baselines'] = baseline_metrics(s, reps, settle)
            np.savez_compressed(Path(run_dir) / f'estimators_{sc}.npz',
                                **{f'{k}_q': v[0] for k, v in reps.items()},
                                **{f'{k}_valid': v[1] for k, v in reps.items()})
        out['spacecraft'][sc] = m
    if any(len(v) for v in load_topics(bag, [f'/sc_{sc}/navigation/acquisition'
                                             for sc in summary.get('spacecraft', [])]).values()):
        out['links'] = link_metrics(bag, summary.get('spacecraft', []), step_s)
    for est in get_str_list(lp, 'scenario.compare_loops', []) if files and loops else []:
        out.setdefault('loops', {})[est] = companion_loop(
            files, est, summary.get('spacecraft', []), c_settle, Path(run_dir) / f'loop_{est}.npz')
    return out


def axis_dict(values) -> dict:
    return {a: v for a, v in zip(AXES, values)}


__all__ = ['run_metrics', 'replay_estimators', 'baseline_metrics', 'spacecraft_series', 'spacecraft_metrics', 'rotvec_errors', 'psd',
           'load_topics']
