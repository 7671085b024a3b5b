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

import copy
import json
import math
import os
import signal as os_signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gw_dynamics.bag.codec import codec_for
from gw_dynamics.bag.shards import BAG_FILE, bag_types, read_bag
from gw_dynamics.framework.constants import ARM_NAMES
from gw_dynamics.framework.module import quat

from gw_navigation.estimators import ESTIMATORS, make_estimator
from gw_navigation.navigation_module import command_of, samples_of

AXES = ('x', 'y', 'z')


def load_topics(bag: Path, topics: list[str], copy: bool = True) -> dict[str, list]:
    """topic -> list of decoded records (bag order), for fast-encodable types. ``copy``
    False keeps the codec's read-only views of each message's own bytes (safe to keep: the
    bytes are the message's, not the file's; a third faster to read a sensor frame)."""
    types = bag_types(bag)
    want = {t for t in topics if t in types}
    codecs = {t: codec_for(types[t]) for t in want}
    out = {t: [] for t in want}
    for topic, _, data in read_bag(bag, want):
        rec = codecs[topic].decode(data)[2]
        out[topic].append(rec.copy() if copy else rec)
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
    st_sigma: np.ndarray | None = None   # the star tracker sigma the filter weighs with [rad]
                                         # (None: not given)


def spacecraft_series(bag: Path, sc: str, step_s: float, max_steps: int | None = None,
                      data: dict | None = None) -> Series | None:
    """The series of one spacecraft from its truth, sensor frames and navigation solutions
    (read from ``bag``, or taken from ``data``: :func:`load_topics` of them, already read)."""
    ns = f'/sc_{sc}'
    topics = [f'{ns}/plant/truth', f'{ns}/sensors/frame', f'{ns}/navigation/solution']
    d = load_topics(bag, topics, copy=False) if data is None else data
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
        st_sigma=np.array([float(r['star_tracker_sigma_rad']) for r in nv]),
    )


def mean_abs(err: np.ndarray, mask: np.ndarray) -> list[float]:
    if not mask.any():
        return [float('nan')] * 3
    return [float(x) for x in np.abs(err[mask]).mean(axis=0)]


def effective_samples(x: np.ndarray, fft: bool = False) -> float:
    """The effective number of independent samples of an autocorrelated series:
    N_eff = N / (2 tau_int), tau_int = 1/2 + the sum of its autocorrelation up to the first lag
    where it falls below 0.05 (at least 1). ``fft``: :func:`effective_samples_rows` of it,
    equal to rounding, O(N log N) where the direct sum (a run's metrics) is O(N^2)."""
    if fft:
        return float(effective_samples_rows(np.asarray(x, dtype=float)[None, :])[0])
    x = x - x.mean()
    ac = np.correlate(x, x, mode='full')[len(x) - 1:]
    ac = ac / ac[0] if ac[0] > 0 else ac
    cut = np.argmax(ac < 0.05) if np.any(ac < 0.05) else len(ac)
    tau = 0.5 + float(ac[1:cut].sum())
    return max(1.0, len(x) / (2.0 * tau))


def effective_samples_rows(x: np.ndarray) -> np.ndarray:
    """:func:`effective_samples` of each row of ``x`` (k, n) at once, the autocorrelation by
    FFT (the simulations of gw_navigation.evaluation.nees_coverage)."""
    x = x - x.mean(axis=1, keepdims=True)
    k, n = x.shape
    f = np.fft.rfft(x, 2 * n, axis=1)
    ac = np.fft.irfft(f * np.conj(f), axis=1)[:, :n]
    ac0 = ac[:, :1]
    ac = np.divide(ac, ac0, out=ac.copy(), where=ac0 > 0)
    low = ac < 0.05
    cut = np.where(low.any(axis=1), low.argmax(axis=1), n)
    cum = np.concatenate([np.zeros((k, 1)), np.cumsum(ac[:, 1:], axis=1)], axis=1)
    tau = 0.5 + np.where(cut > 1, cum[np.arange(k), np.maximum(cut - 1, 0)], 0.0)
    return np.maximum(1.0, n / (2.0 * tau))


def nees_band(n_eff: float, dof: int = 3) -> tuple[float, float]:
    """The 95 % band of a time-averaged NEES of ``dof`` degrees of freedom over ``n_eff``
    independent samples: chi-square(dof n_eff) / n_eff."""
    from scipy import stats         # here, not at import: scripts' --help stays instant
    return (float(stats.chi2.ppf(0.025, dof * n_eff) / n_eff),
            float(stats.chi2.ppf(0.975, dof * n_eff) / n_eff))


def nees_stats(err: np.ndarray, p: np.ndarray, mask: np.ndarray,
               model: dict | None = None) -> dict:
    """Time-averaged attitude NEES and its 95 % band. The series is autocorrelated, so the
    band is that of its effective sample count: ``model`` (the filter's own error dynamics,
    :func:`gw_navigation.evaluation.nees_model.run_band`: ``band_from`` 'filter') when given,
    else the count estimated from the series itself (:func:`effective_samples`, biased high
    at a few tens of samples, so that band is too narrow: ``band_from`` 'series').
    ``n_effective_series`` is that estimate in either case."""
    e, pp = err[mask], p[mask]
    ok = np.array([np.all(np.isfinite(x)) and np.linalg.det(x) > 0 for x in pp], dtype=bool)
    e, pp = e[ok], pp[ok]
    if len(e) < 10:
        return {}
    nees = np.einsum('ij,ij->i', e, np.linalg.solve(pp, e[:, :, None])[:, :, 0])
    n_series = effective_samples(nees)
    if model is not None and 'error' not in model:
        n_eff, (lo, hi), src = model['n_effective'], model['band_95'], 'filter'
        noise = model.get('star_tracker_noise')
    else:
        n_eff, src = round(n_series, 1), 'series'
        lo, hi = nees_band(n_series)
    m = float(nees.mean())
    out = {'mean': m, 'dof': 3, 'n_samples': int(len(nees)), 'n_effective': n_eff,
           'band_95': [lo, hi], 'within_band': bool(lo <= m <= hi), 'band_from': src,
           'n_effective_series': round(n_series, 1)}
    if src == 'filter' and noise is not None:
        out['band_star_tracker_noise'] = noise
    if model is not None and 'error' in model:
        out['model_band_error'] = model['error']
    return out


BANDS_HZ = ((0.001, 0.01), (0.01, 0.1), (0.1, 1.0))


def band_rms(x: np.ndarray, fs: float, lo: float, hi: float) -> list[float]:
    """rms of each column of ``x`` within [lo, hi) Hz (integral of its Welch PSD)."""
    nper = min(len(x), 4096)
    from scipy import signal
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
    from scipy import signal
    f, p = signal.welch(x, fs=fs, nperseg=min(len(x), nperseg), axis=0)
    return f, np.sqrt(p)


def err_table(e_m, e_e) -> list[float]:
    return [float((m - e) / m) if m > 0 else float('nan') for m, e in zip(e_m, e_e)]


def spacecraft_metrics(s: Series, settle_s: float, control_settle_s: float | None = None,
                       nees_model: dict | None = None) -> dict:
    """The statistics of one spacecraft's series; ``nees_model``: the band of its NEES from
    its filter's error dynamics (:func:`model_band`), None: estimated from the series."""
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
        'nees_attitude': nees_stats(e_est, s.p_att, m_est, nees_model),
        'control_settle_s': settle_s if control_settle_s is None else control_settle_s,
        'control_error': control_stats(ctrl, cmask & s.est_valid),
        'mosa2_control_error': control_stats(
            (s.alpha_true - s.alpha_ref)[:, None], cmask & s.est_valid) if len(s.alpha_true) else {},
    }


def model_band(files, overrides: dict | None, sc: str, s: Series, settle_s: float,
               dt_s: float, missing: list | None = None) -> dict | None:
    """The NEES band of spacecraft ``sc``'s series ``s`` from its filter's own error dynamics
    (:func:`gw_navigation.evaluation.nees_model.run_band`), for :func:`spacecraft_metrics`;
    None for an estimator without that model (the star-tracker-only filters: their band is
    estimated from the series) or a run without its parameter files; ``{'error': why}``
    where it is not this run's: parameter files of the run missing (``missing``), the
    parameters building another estimator than the recorded one, the recorded attitude
    covariance not the model's (a sensor outage or rejection, a reset:
    :func:`~gw_navigation.evaluation.nees_model.check_covariance`), or the filter not
    building. A star tracker noise estimated on board is taken as recorded (``s.st_sigma``)."""
    if not files or not has_model_band(s):
        return None
    if missing:
        return {'error': f'{sc}: no model NEES band (parameter files of the run missing: '
                         f'{", ".join(str(f) for f in missing)})'}
    from gw_navigation.evaluation import nees_model as NM
    try:
        b = NM.run_band(files, overrides, sc, len(s.t_s), settle_s, dt_s, s.st_sigma)
    except ValueError as exc:
        return {'error': str(exc)}
    if b['estimator'] != s.estimator:
        return {'error': f'{sc}: no model NEES band (the parameters build estimator '
                         f'{ESTIMATOR_NAMES.get(b["estimator"], b["estimator"])}, the run ran '
                         f'{ESTIMATOR_NAMES.get(s.estimator, s.estimator)})'}
    why = NM.check_covariance(s.p_att, b['p_att_rad2'])
    if why is not None:
        return {'error': f'{sc}: no model NEES band ({why})'}
    return {k: b[k] for k in ('n_effective', 'band_95', 'skewness', 'n_samples',
                              'star_tracker_noise')}


def has_model_band(s: Series) -> bool:
    """Whether the estimator of series ``s`` has the model band (the MEKF and the small-angle
    filter, which is it)."""
    return ESTIMATOR_NAMES.get(s.estimator) in ('mekf', 'small_angle')


ESTIMATOR_NAMES = {v: k for k, v in ESTIMATORS.items()}
BASELINES = ('mekf', 'st_kf', 'small_angle', 'star_tracker')


def replay_estimators(bag: Path, sc: str, params: dict, names, eph=None,
                      max_steps: int | None = None, data: dict | None = None) -> dict:
    """Re-run estimator cores offline on the recorded sensor frames and commands of one
    spacecraft: ``name -> (n, 4) q_est`` (identity rows where not yet valid) and ``name ->
    valid mask``. The estimators are deterministic functions of those inputs, so the one that
    ran in the loop is reproduced bit for bit (a check of the replay itself). ``data``: the
    spacecraft's topics already read (:func:`load_topics`), else they are read from ``bag``."""
    ns = f'/sc_{sc}'
    d = load_topics(bag, [f'{ns}/sensors/frame', f'{ns}/dfacs/cmd', f'{ns}/navigation/solution'],
                    copy=False) if data is None else data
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
    # the estimators side by side, step by step: the step's inputs (the frame's samples, the
    # command, the ephemeris position, the reference) made once for all of them, read-only
    # (an estimator that wrote into them would raise, not change another's inputs), each
    # estimator its own Samples and Command objects
    names = list(names)
    ests = {name: make_estimator(params, dt, name) for name in names}
    qs = {name: np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)) for name in names}
    oks = {name: np.zeros(n, dtype=bool) for name in names}
    log: list[str] = []
    for k in range(n):
        cmd = command_of(cmds[k - 1]) if 0 < k <= len(cmds) else None
        if cmd is not None:
            _read_only(cmd.__dict__.values())
        smp = samples_of(frames[k])
        _read_only((smp.q_bi_st, smp.tm))
        pos = eph.pos(isc, k * dt)
        q_ref = quat(navs[k]['q_bi_ref'])
        _read_only((pos, q_ref))
        for name, est in ests.items():
            e = est.step(k, copy.copy(smp), copy.copy(cmd), pos, log, q_ref)
            log.clear()
            if e is not None:
                qs[name][k], oks[name][k] = e.q, True
    return {name: (qs[name], oks[name]) for name in names}


def _read_only(arrays) -> None:
    for a in arrays:
        if isinstance(a, np.ndarray):
            a.flags.writeable = False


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
    d = load_topics(bag, topics, copy=False)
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


# ----------------------------------------------------------------------------- progress
class Progress:
    """One line per phase of the evaluation on stderr, ``[label elapsed s] what``; nothing
    when ``quiet``. ``t0`` (time.monotonic()) lets worker processes count from the caller's
    start."""

    def __init__(self, label: str, quiet: bool = False, t0: float | None = None, stream=None):
        self.label, self.quiet = label, bool(quiet)
        self.t0 = time.monotonic() if t0 is None else t0
        self.stream = stream

    def elapsed(self) -> float:
        return time.monotonic() - self.t0

    def __call__(self, what: str) -> None:
        if not self.quiet:
            print(f'[{self.label} {self.elapsed():6.1f} s] {what}', file=self.stream or sys.stderr,
                  flush=True)


# ----------------------------------------------------------------------------- workers
def usable_cpus() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


class TaskError(RuntimeError):
    pass


WORKER_CODE = 'from gw_navigation.evaluation.analysis import worker_main; worker_main()'


def worker_main() -> None:
    """A worker process of :func:`run_tasks`: ``(fn, args, kwargs)`` pickled on stdin, its
    ``(True, result)`` or ``(False, error text)`` pickled to the file descriptor argv[1]."""
    import pickle
    import traceback

    from gw_dynamics.framework.process import set_parent_death_signal
    set_parent_death_signal()                   # no orphan if the caller is killed
    fd = int(sys.argv[1])
    try:
        fn, args, kwargs = pickle.load(sys.stdin.buffer)
        reply = (True, fn(*args, **kwargs))
    except KeyboardInterrupt:
        os._exit(130)
    except BaseException as exc:  # noqa: BLE001 - handed to the caller, who raises it
        traceback.print_exc()                   # the whole story on stderr, the gist returned
        reply = (False, f'{type(exc).__name__}: {exc}')
    with os.fdopen(fd, 'wb') as f:
        pickle.dump(reply, f, protocol=pickle.HIGHEST_PROTOCOL)


class _Worker:
    """One task in a fresh interpreter (``python -c WORKER_CODE``): no state shared with
    the caller, whatever its main module; the result comes back on a pipe of its own."""

    def __init__(self, key, fn, args, kwargs):
        import pickle
        import subprocess
        self.key = key
        r, w = os.pipe()
        try:
            self.proc = subprocess.Popen([sys.executable, '-c', WORKER_CODE, str(w)],
                                         stdin=subprocess.PIPE, pass_fds=(w,))
        except BaseException:
            os.close(r)
            raise
        finally:
            os.close(w)
        self.result = os.fdopen(r, 'rb')
        try:
            self.proc.stdin.write(pickle.dumps((fn, args, kwargs), protocol=pickle.HIGHEST_PROTOCOL))
            self.proc.stdin.close()
        except BrokenPipeError:
            pass

    def fileno(self) -> int:
        return self.result.fileno()

    def collect(self):
        import pickle
        data = self.result.read()
        self.result.close()
        code = self.proc.wait()
        if not data and code in (130, -os_signal.SIGINT):      # Ctrl-C reached the worker too
            raise KeyboardInterrupt(f'{self.key}: interrupted')
        if not data:
            raise TaskError(f'{self.key}: its worker process ended without a result '
                            f'(exit status {code})')
        ok, val = pickle.loads(data)
        if not ok:
            raise TaskError(f'{self.key}: {val}')
        return val

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(5)
            except Exception:  # noqa: BLE001
                self.proc.kill()
                self.proc.wait()
        if not self.result.closed:
            self.result.close()


def run_tasks(tasks: list[tuple[str, object, tuple, dict]], workers: int | None = None,
              on_done=None) -> dict:
    """Run independent ``(key, fn, args, kwargs)`` tasks, at most ``workers`` at a time
    (default: the usable CPUs), each in a worker process of its own (a fresh interpreter:
    ``fn`` is a module-level function, its arguments and result picklable) -> key ->
    result, in the order of ``tasks``. One worker, or one task, runs them here, in order.
    The first failure raises TaskError naming the task (the other processes are ended), and
    an interruption ends them too: no process is left running. ``on_done(key, result)`` is
    called as each one ends."""
    workers = usable_cpus() if workers is None else max(1, int(workers))
    results: dict = {}
    if workers == 1 or len(tasks) <= 1:
        for key, fn, args, kwargs in tasks:
            results[key] = fn(*args, **kwargs)
            if on_done:
                on_done(key, results[key])
        return {k: results[k] for k, *_ in tasks}
    from multiprocessing.connection import wait
    pending = list(tasks)
    running: list[_Worker] = []
    try:
        while pending or running:
            while pending and len(running) < workers:
                running.append(_Worker(*pending.pop(0)))
            for w in wait(running):
                running.remove(w)
                results[w.key] = w.collect()
                if on_done:
                    on_done(w.key, results[w.key])
    finally:
        for w in running:
            w.stop()
    return {k: results[k] for k, *_ in tasks}


# ----------------------------------------------------------------------------- series cache
def bag_key(bag: Path) -> dict:
    """What identifies a bag's content for the series cache: its file's path, size and
    modification time (a rewritten or recovered bag is another key)."""
    bag = Path(bag)
    f = bag / BAG_FILE if bag.is_dir() else bag
    try:
        st = f.stat()
        return {'bag': str(f.resolve()), 'size': int(st.st_size), 'mtime_ns': int(st.st_mtime_ns)}
    except OSError:
        return {'bag': str(f), 'size': -1, 'mtime_ns': -1}


def series_cache_path(run_dir: Path, sc: str) -> Path:
    return Path(run_dir) / '.run' / 'evaluation' / f'series_{sc}.npz'


SERIES_FIELDS = ('t_s', 'q_true', 'q_meas', 'st_valid', 'q_est', 'est_valid', 'q_ref', 'p_att',
                 'alpha_true', 'alpha_ref')


def save_series_cache(run_dir: Path, sc: str, s: Series, bag: Path, max_steps: int | None,
                      paa: tuple | None = None) -> None:
    """The series the metrics read from the bag, for the report (RUN/.run/evaluation/):
    keyed by :func:`bag_key` and ``max_steps``, so that a report reads the bag only if it
    changed. A failure to write it costs the report a read, nothing else."""
    path = series_cache_path(run_dir, sc)
    arrays = {k: getattr(s, k) for k in SERIES_FIELDS}
    arrays['estimator'] = np.array(s.estimator)
    if s.st_sigma is not None:
        arrays['st_sigma'] = s.st_sigma
    if paa is not None:
        arrays['paa_t_s'], arrays['paa_inplane_rad'], arrays['paa_outplane_rad'] = paa
    arrays['key'] = np.array(json.dumps(dict(bag_key(bag), max_steps=max_steps)))
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.stem + '.tmp.npz')
        np.savez(tmp, **arrays)
        os.replace(tmp, path)
    except OSError:
        pass


def load_series_cache(run_dir: Path, sc: str, bag: Path, min_steps: int = 0):
    """(Series, PAA (t, in-plane, out-of-plane) or None) cached by the metrics of the same
    bag, if there is one that holds the whole bag (made without ``max_steps``, or with at
    least ``min_steps`` steps); else None."""
    path = series_cache_path(run_dir, sc)
    if not path.is_file():
        return None
    try:
        with np.load(path) as z:
            key = json.loads(str(z['key']))
            want = bag_key(bag)
            if any(key.get(k) != v for k, v in want.items()):
                return None
            n = len(z['t_s'])
            if key.get('max_steps') is not None and n < min_steps:
                return None
            s = Series(**{k: z[k] for k in SERIES_FIELDS}, estimator=int(z['estimator']),
                       st_sigma=z['st_sigma'] if 'st_sigma' in z.files else None)
            paa = (z['paa_t_s'], z['paa_inplane_rad'], z['paa_outplane_rad']) \
                if 'paa_t_s' in z.files else None
        return s, paa
    except (OSError, ValueError, KeyError, TypeError):
        return None


def spacecraft_topics(sc: str) -> list[str]:
    """The per-step topics of a spacecraft the metrics and the report read."""
    from gw_dynamics.bag.shards import per_step_topics
    return per_step_topics([sc])


def paa_of(records: list) -> tuple:
    """(t index steps, in-plane (n, 2), out-of-plane (n, 2)) of NavSolution records."""
    return (np.array([int(r['step']) for r in records], dtype=float),
            np.array([r['paa_inplane_rad'] for r in records], dtype=float).reshape(-1, 2),
            np.array([r['paa_outplane_rad'] for r in records], dtype=float).reshape(-1, 2))


def spacecraft_task(run_dir: str, bag: str, sc: str, step_s: float, settle: float,
                    c_settle: float, files: list[str], baselines: bool,
                    max_steps: int | None, quiet: bool, t0: float,
                    missing_files: list[str] | None = None) -> dict | None:
    """Everything the metrics compute for one spacecraft, from one read of its topics:
    its series and statistics, the baselines replayed on its recorded inputs (saved to
    RUN/estimators_<sc>.npz for the report) and the series cache for the report. Runs in
    a worker process or in the caller's (see :func:`run_metrics`)."""
    prog = Progress('metrics', quiet, t0)
    bag, run_dir = Path(bag), Path(run_dir)
    prog(f'SC {sc.upper()}: reading its topics from the bag')
    d = load_topics(bag, spacecraft_topics(sc))
    s = spacecraft_series(bag, sc, step_s, max_steps, data=d)
    if s is None:
        prog(f'SC {sc.upper()}: not in the bag')
        return None
    files = [Path(f) for f in files]
    if files and has_model_band(s):
        prog(f'SC {sc.upper()}: its NEES band from its filter\'s error dynamics')
    m = spacecraft_metrics(s, settle, c_settle,
                           model_band(files, {}, sc, s, settle, step_s, missing_files))
    m['estimator_name'] = ESTIMATOR_NAMES.get(s.estimator, str(s.estimator))
    nv = d.get(f'/sc_{sc}/navigation/solution', [])[:len(s.t_s)]
    steps, inp, out = paa_of(nv)
    save_series_cache(run_dir, sc, s, bag, max_steps, (steps * step_s, inp, out))
    if baselines and files:
        from gw_dynamics.framework.params import load_node_params
        p = load_node_params(files, f'/sc_{sc}/navigation', {})
        names = [b for b in BASELINES if b != m['estimator_name']]
        prog(f'SC {sc.upper()}: replaying the baselines {", ".join(names)} on its recorded inputs')
        reps = replay_estimators(bag, sc, p, names, None, max_steps, data=d)
        m['baselines'] = baseline_metrics(s, reps, settle)
        np.savez_compressed(run_dir / f'estimators_{sc}.npz',
                            **{f'{k}_q': v[0] for k, v in reps.items()},
                            **{f'{k}_valid': v[1] for k, v in reps.items()})
    return m


def loop_task(files: list[str], est: str, spacecraft: list[str], c_settle: float, out_npz: str,
              quiet: bool, t0: float) -> dict:
    prog = Progress('metrics', quiet, t0)
    prog(f'companion loop {est} (all spacecraft): running the closed loop again with {est} '
         'feeding DFACS')
    return companion_loop([Path(f) for f in files], est, spacecraft, c_settle, Path(out_npz))


def settle_times(launcher_params: dict, sim_s: float) -> tuple[float, float]:
    """(estimator, control) settling times of a run of ``sim_s`` seconds, from the launcher's
    parameters: ``scenario.metrics.settle_s`` (default min(100 s, 10 % of the run)) and
    ``scenario.metrics.control_settle_s`` (default the former), each at most half the run."""
    from gw_dynamics.framework.params import get_float
    settle = get_float(launcher_params, 'scenario.metrics.settle_s', min(100.0, 0.1 * sim_s), min=0.0)
    settle = min(settle, 0.5 * sim_s)
    c_settle = get_float(launcher_params, 'scenario.metrics.control_settle_s', settle, min=0.0)
    return settle, min(c_settle, 0.5 * sim_s)


def topic_counts(bag: Path) -> dict[str, int] | None:
    """topic -> message count from a bag directory's metadata.yaml (None without one)."""
    import yaml
    meta = Path(bag) / 'metadata.yaml'
    try:
        info = yaml.safe_load(meta.read_text())['rosbag2_bagfile_information']
        return {t['topic_metadata']['name']: int(t['message_count'])
                for t in info['topics_with_message_count']}
    except (OSError, ValueError, TypeError, KeyError, AttributeError, yaml.YAMLError):
        return None


def run_metrics(run_dir: Path, summary: dict, baselines: bool | None = None, loops: bool = True,
                max_steps: int | None = None, bag: Path | None = None, quiet: bool = False,
                workers: int | None = None) -> dict:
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
    with the part of the original run it replayed).

    The work is independent per spacecraft (one read of its topics, its statistics, its
    baselines replayed) and per companion loop: it runs in up to ``workers`` processes
    (default: the usable CPUs; 1: all here, in order), the longest (the companion loops)
    first; the numbers do not depend on it. Progress goes to stderr, a line per phase with
    the seconds since the start, unless ``quiet``. The series read go to
    RUN/.run/evaluation/ for the report (:func:`load_series_cache`)."""
    from gw_dynamics.framework.params import get_bool, get_str_list, load_node_params
    prog = Progress('metrics', quiet)
    bag = Path(bag) if bag is not None else Path(run_dir) / 'bag'
    step_s = summary['step_ns'] / 1e9
    files = [Path(f) for f in summary.get('param_files', []) if Path(f).is_file()]
    missing = [str(f) for f in summary.get('param_files', []) if not Path(f).is_file()]
    lp = load_node_params(files, '/launcher', {}) if files else {}
    settle, c_settle = settle_times(lp, float(summary['sim_s']))
    if baselines is None:
        baselines = get_bool(lp, 'scenario.metrics.baselines', True)
    scs = list(summary.get('spacecraft', []))
    compare = get_str_list(lp, 'scenario.compare_loops', []) if files and loops else []
    if workers is None and not compare and not (baselines and files) and \
            int(summary.get('n_steps') or 0) < 20000:
        workers = 1         # reading a short bag only: a worker's start-up would cost more
    prog(f'metrics of {bag}: {len(scs)} spacecraft'
         + (', baselines replayed' if baselines and files else '')
         + (f', companion loop(s) {", ".join(compare)}' if compare else '')
         + f'; up to {workers or usable_cpus()} processes')
    tasks = [(f'loop {est}', loop_task,
              ([str(f) for f in files], est, scs, c_settle, str(Path(run_dir) / f'loop_{est}.npz'),
               quiet, prog.t0), {}) for est in compare]
    tasks += [(f'sc {sc}', spacecraft_task,
               (str(run_dir), str(bag), sc, step_s, settle, c_settle, [str(f) for f in files],
                bool(baselines), max_steps, quiet, prog.t0, missing), {}) for sc in scs]

    def done(key, res):
        if key.startswith('loop'):
            prog(f'companion {key}: done (its kernel ran {res.get("wall_s")} s)')
        else:
            prog(f'SC {key[3:].upper()}: done' if res is not None else f'SC {key[3:].upper()}: no data')
    res = run_tasks(tasks, workers, done)
    out = {'settle_s': settle, 'control_settle_s': c_settle, 'spacecraft': {}}
    for sc in scs:
        if res[f'sc {sc}'] is not None:
            out['spacecraft'][sc] = res[f'sc {sc}']
    counts = topic_counts(bag) if Path(bag).is_dir() else None
    acq = [f'/sc_{sc}/navigation/acquisition' for sc in scs]
    if counts is not None:
        has_acq = any(counts.get(t, 0) > 0 for t in acq)
    else:
        has_acq = any(len(v) for v in load_topics(bag, acq, copy=False).values())
    if has_acq:
        prog('laser link acquisition: reading the events, frames and arriving beams')
        out['links'] = link_metrics(bag, scs, step_s)
    injected = (summary.get('faults') or {}).get('injected') or []
    fdir = [f'/sc_{sc}/fdir/events' for sc in scs]
    has_fdir = any(counts.get(t, 0) > 0 for t in fdir) if counts is not None else True
    if injected or has_fdir:
        from gw_navigation.evaluation.faults import fault_metrics
        prog('faults: matching the injected faults with the on-board FDIR events')
        out['faults'] = fault_metrics(bag, scs, step_s, injected)
    for est in compare:
        out.setdefault('loops', {})[est] = res[f'loop {est}']
    prog('metrics done')
    return out


def axis_dict(values) -> dict:
    return {a: v for a, v in zip(AXES, values)}


__all__ = ['has_model_band', 'model_band', 'run_metrics', 'replay_estimators', 'baseline_metrics', 'spacecraft_series', 'spacecraft_metrics', 'rotvec_errors', 'psd',
           'load_topics']
