"""Report of a run, from its bag and summary (no middleware): the paper's Figs 9-11 and Table 2,
the estimator comparison, the point-ahead angles seen during the run and the acquisition
timeline, written as PNG figures and ``report.md`` into ``RUN/report/``.

    scripts/report.sh RUN_DIR [--recompute] [--spacecraft a] [--quiet]

(``python -m gw_navigation.evaluation.report``); ``scripts/run.sh`` calls it at the end of a run (unless
``--no-report``). ``--recompute`` recomputes the metrics from the bag (baselines replayed
offline, companion loops re-run) and rewrites them into ``summary.json``.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from gw_dynamics.bag.shards import BagMetadataError, bag_health
from gw_dynamics.framework import cli
from gw_dynamics.framework.outdir import atomic_write_text
from gw_dynamics.framework.constants import spacecraft_list

from gw_navigation.evaluation import analysis as A
from gw_navigation.evaluation.analysis import Progress, TaskError

STATE_COLOURS = {
    'IDLE': '#dddddd', 'PRE_POINTING': '#9ecae1', 'SCANNING': '#fdae6b', 'STARING': '#c7e9c0',
    'CCD_ALIGN': '#74c476', 'ROUGH': '#fd8d3c', 'FINE': '#6baed6', 'TRACKING': '#31a354',
    'FAILED': '#de2d26',
}


def _neff(n) -> str:
    """An effective sample count as printed: one decimal (the filter's is kept to three)."""
    try:
        return f'{float(n):.1f}'
    except (TypeError, ValueError):
        return '?'


def _plt():
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt


def _zoom_window(t: np.ndarray, width_s: float) -> np.ndarray:
    """A window of ``width_s`` in the middle of the second half of the run."""
    if len(t) == 0:
        return np.zeros(0, dtype=bool)
    c = t[0] + 0.75 * (t[-1] - t[0])
    return (t >= c - width_s / 2) & (t <= c + width_s / 2)


def zoom_ylim(*series, pct: float = 0.5, pad: float = 0.3, min_span: float = 1e-4):
    """y-limits of an enlarged view that zooms in *value* as well as in time: the robust
    spread (the ``pct`` and ``100 - pct`` percentiles) of the given series, widened by
    ``pad`` of it on each side, at least ``min_span`` wide (a constant series); None when
    no finite value is given. The series to follow (true, estimated, the estimation error)
    are given, not the measurement, whose noise would set the scale again."""
    vals = [np.ravel(np.asarray(x, dtype=float)) for x in series if np.size(x)]
    v = np.concatenate(vals) if vals else np.zeros(0)
    v = v[np.isfinite(v)]
    if not len(v):
        return None
    lo, hi = np.percentile(v, [pct, 100.0 - pct])
    span = max(hi - lo, min_span)
    mid = 0.5 * (lo + hi)
    half = 0.5 * span + pad * span
    return float(mid - half), float(mid + half)


def _rms(x: np.ndarray) -> float:
    x = np.asarray(x, dtype=float)
    return float(np.sqrt(np.mean(x * x))) if len(x) else float('nan')


def _off_scale_note(a, text: str) -> None:
    """What an enlarged panel leaves off its scale, said in its title."""
    a.set_title(text, fontsize=7.5, color='0.25')


def estimator_label(s: A.Series) -> str:
    """The name of the estimator that produced the series' estimate (its NavSolution's
    ``estimator`` field): 'mekf', 'st_kf', ..."""
    return A.ESTIMATOR_NAMES.get(s.estimator, str(s.estimator))


def fig_attitude(s: A.Series, sc: str, path: Path, replay: bool = False) -> dict:
    """Fig. 9: measured, true and estimated attitude angles (relative to the desired attitude,
    so that the slow turn of the constellation does not hide the micro-radians) with an
    enlarged view that zooms in time and in value: its y-range is that of the true and
    estimated angles (:func:`zoom_ylim`), so that the estimate is seen to follow the truth;
    the star-tracker measurement, whose noise is some 20 times that range, is mostly off
    its scale (its rms in the window is written in the panel). Returns the y-limits of the
    enlarged panels (tests)."""
    plt = _plt()
    true = A.rotvec_errors(s.q_ref, s.q_true)
    meas = A.rotvec_errors(s.q_ref, s.q_meas)
    est = A.rotvec_errors(s.q_ref, s.q_est)
    z = _zoom_window(s.t_s, 30.0)
    name = estimator_label(s)
    est_label = f'estimated ({name}{", replayed open loop" if replay else ""})'
    fig, ax = plt.subplots(3, 2, figsize=(11, 7.5), sharex='col',
                           gridspec_kw={'width_ratios': [2.2, 1]})
    limits = {}
    for i, axis in enumerate(('theta (x)', 'phi (y)', 'psi (z)')):
        for col, m in ((0, np.ones_like(z)), (1, z)):
            a = ax[i, col]
            ok = m & s.st_valid
            a.plot(s.t_s[ok], meas[ok, i] * 1e6, '.', ms=1.0 if col == 0 else 2.5, color='0.6',
                   label='measured (star tracker)', zorder=1)
            a.plot(s.t_s[m], true[m, i] * 1e6, '-', lw=0.9 if col == 0 else 1.6, color='C0',
                   label='true', zorder=2)
            e = m & s.est_valid
            a.plot(s.t_s[e], est[e, i] * 1e6, '-', lw=0.9, color='C1', label=est_label,
                   zorder=3)
            a.grid(alpha=0.3)
            if col == 1:
                lim = zoom_ylim(true[m, i] * 1e6, est[e, i] * 1e6)
                if lim is not None:
                    a.set_ylim(*lim)
                    limits['xyz'[i]] = lim
                    _off_scale_note(a, f'measured − true: rms {_rms((meas - true)[ok, i]) * 1e6:.2g} '
                                       f'µrad (off scale)\nestimated − true: rms '
                                       f'{_rms((est - true)[e, i]) * 1e6:.2g} µrad')
        ax[i, 0].set_ylabel(f'{axis} [µrad]')
    ax[0, 0].legend(loc='upper right', fontsize=8, markerscale=6)
    _finish_with_zoom(plt, fig, ax, f'SC {sc.upper()}: attitude relative to the desired attitude', path)
    return limits


def fig_errors(s: A.Series, sc: str, path: Path, replay: bool = False) -> dict:
    """Fig. 10: measurement and estimation errors per axis, with an enlarged view that zooms
    in time and in value (the y-range of the estimation error, :func:`zoom_ylim`; the
    measurement error is mostly off its scale, its rms written in the panel). Returns the
    y-limits of the enlarged panels (tests)."""
    plt = _plt()
    em = A.rotvec_errors(s.q_true, s.q_meas)
    ee = A.rotvec_errors(s.q_true, s.q_est)
    z = _zoom_window(s.t_s, 60.0)
    name = estimator_label(s)
    fig, ax = plt.subplots(3, 2, figsize=(11, 7.5), sharex='col',
                           gridspec_kw={'width_ratios': [2.2, 1]})
    limits = {}
    for i, axis in enumerate('xyz'):
        for col, m in ((0, np.ones_like(z)), (1, z)):
            a = ax[i, col]
            ok = m & s.st_valid
            if col == 0:
                a.plot(s.t_s[ok], em[ok, i] * 1e6, '-', lw=0.4, color='0.6', label='measurement error')
            else:                        # points: the few inside the enlarged scale, no lines across it
                a.plot(s.t_s[ok], em[ok, i] * 1e6, '.', ms=2.5, color='0.6')
            e = m & s.est_valid
            a.plot(s.t_s[e], ee[e, i] * 1e6, '-', lw=0.9 if col == 0 else 1.3, color='C3',
                   label=f'estimation error ({name}{", replayed open loop" if replay else ""})')
            a.grid(alpha=0.3)
            if col == 1:
                lim = zoom_ylim(ee[e, i] * 1e6)
                if lim is not None:
                    a.set_ylim(*lim)
                    limits[axis] = lim
                    _off_scale_note(a, f'measurement error: rms {_rms(em[ok, i]) * 1e6:.2g} µrad '
                                       f'(mostly off scale)\nestimation error: rms '
                                       f'{_rms(ee[e, i]) * 1e6:.2g} µrad')
        ax[i, 0].set_ylabel(f'{axis} [µrad]')
    ax[0, 0].legend(loc='upper right', fontsize=8)
    _finish_with_zoom(plt, fig, ax, f'SC {sc.upper()}: attitude measurement and estimation errors', path)
    return limits


def _finish_with_zoom(plt, fig, ax, title: str, path: Path) -> None:
    """Titles, time labels and the file of a 3 x 2 figure (whole run | enlarged view)."""
    ax[0, 0].set_title(title)
    ax[0, 1].set_title('enlarged view, in time and in value\n' + ax[0, 1].get_title(),
                       fontsize=8.5)
    ax[2, 0].set_xlabel('t [s]')
    ax[2, 1].set_xlabel('t [s]')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# styles of the estimator comparison: the estimator of the series (in the loop, or replayed
# open loop) a wide translucent band under everything, each other estimator a thin line with
# its own marker on top, so that one that coincides with it (the small-angle filter near its
# linearisation attitude and the MEKF) is seen on the band instead of hiding behind it
EST_STYLE = {'mekf': dict(color='C0', lw=1.0, marker='D', ms=3.0, mfc='none'),
             'small_angle': dict(color='C2', lw=1.0, ls='--', marker='o', ms=3.5, mfc='none'),
             'st_kf': dict(color='C1', lw=1.0, marker='s', ms=3.0, mfc='none'),
             'star_tracker': dict(color='C3', lw=0.8, marker='v', ms=3.0, mfc='none')}
RUNNING_STYLE = dict(color='k', lw=5.0, alpha=0.3, solid_capstyle='butt')


def log_binned_asd(e: np.ndarray, fs: float, per_decade: int = 15):
    """(f, ASD) of each column of ``e``: Welch periodogram with the longest segments the
    series allows (2^15 samples: down to 0.3 mHz at 10 Hz) averaged in log-spaced bins, so
    the slow part shows and the fast part is not a band of noise."""
    f, asd = A.psd(e, fs, nperseg=2 ** 15)
    f, p = f[1:], asd[1:] ** 2
    edges = np.logspace(np.log10(f[0]), np.log10(f[-1]) + 1e-9,
                        int(np.log10(f[-1] / f[0]) * per_decade) + 2)
    idx = np.digitize(f, edges)
    fb, pb = [], []
    for b in np.unique(idx):
        m = idx == b
        fb.append(np.exp(np.log(f[m]).mean()))
        pb.append(p[m].mean(axis=0))
    return np.array(fb), np.sqrt(np.array(pb))


def fig_estimators(s: A.Series, reps: dict, sc: str, settle_s: float, path: Path,
                   replay: bool = False) -> dict:
    """Estimation error of every estimator (the one of the series, in the loop or replayed
    open loop, and the baselines replayed on the same recorded inputs): (top) amplitude
    spectral density per axis, down to 1/3300 s (the slowest part is where the estimators
    differ), each labelled with its mean |error|; (bottom) each estimator's ASD relative to
    that of the series' estimator, on a log scale, so that one that coincides with it (ratio
    1) is seen. Returns name -> largest |ratio - 1| over the bins and axes (tests)."""
    plt = _plt()
    fs = 1.0 / (s.t_s[1] - s.t_s[0]) if len(s.t_s) > 1 else 10.0
    mask = s.t_s >= settle_s
    running = estimator_label(s)
    ref_label = f'{running} ({"replayed open loop" if replay else "in the loop"})'
    order = ('star_tracker', 'st_kf', 'mekf', 'small_angle')
    series = {ref_label: (s.q_est, s.est_valid)}
    series.update({k: reps[k] for k in sorted(reps, key=lambda x: order.index(x) if x in order else 9)
                   if k != running})
    fig, ax = plt.subplots(2, 3, figsize=(13, 7.0), sharex=True,
                           gridspec_kw={'height_ratios': [2.0, 1.0]})
    ref = None
    deviation = {}
    for j, (name, (q, ok)) in enumerate(series.items()):
        n = min(len(q), len(s.q_true))
        m = mask[:n] & ok[:n]
        if m.sum() < 64:
            continue
        e = A.rotvec_errors(s.q_true[:n][m], q[:n][m])
        f, asd = log_binned_asd(e, fs)
        if j == 0:
            ref = (f, asd)
            style = dict(RUNNING_STYLE, zorder=1)
        else:
            style = dict(EST_STYLE.get(name, dict(lw=0.9, marker='.')), zorder=2 + j)
        ratio = None
        if ref is not None and j > 0:
            ratio = np.exp(np.array([np.interp(np.log(ref[0]), np.log(f), np.log(asd[:, i]))
                                     for i in range(3)]).T - np.log(ref[1]))
            deviation[name] = float(np.nanmax(np.abs(ratio - 1.0)))
        same = '' if ratio is None or deviation[name] > 0.02 else \
            f' (= {running} within {100 * deviation[name]:.1g} %)'
        for i in range(3):
            ax[0, i].loglog(f, asd[:, i], label=f'{name}: ē_e {np.abs(e[:, i]).mean():.2e} rad{same}',
                            **style)
            if ratio is not None:
                ax[1, i].loglog(ref[0], ratio[:, i], **style)
    for i, a in enumerate(ax[0]):
        a.set_title(f'SC {sc.upper()} estimation error, {"xyz"[i]}')
        a.grid(alpha=0.3, which='both')
        a.legend(fontsize=7, loc='lower left')
    for i, a in enumerate(ax[1]):
        a.axhline(1.0, **dict(RUNNING_STYLE, zorder=1))
        a.set_xlabel('f [Hz]')
        a.grid(alpha=0.3, which='both')
    ax[0, 0].set_ylabel('ASD [rad/√Hz]')
    ax[1, 0].set_ylabel(f'ASD / ASD of {running}')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return deviation


# Why Fig. 11's spectra fall to ~1e-16 at 5 Hz: every torque on the spacecraft (the
# commanded ones and the disturbances, plant/core.py step) is held over each 0.1 s step, and
# the attitude sampled at the step rate of a rigid body driven by such a zero-order-held torque
# is the ZOH equivalent of 1/(J s^2), T^2 / (2 J) (z + 1) / (z - 1)^2: a zero at z = -1, the
# Nyquist frequency f_s / 2 = 5 Hz. The ASD of the control error falls as |cos(pi f / f_s)|
# towards 5 Hz and its Nyquist bin is zero to round-off: physics of the sampled plant, not a
# window artefact. The figure leaves the Nyquist bin out and says so.
NYQUIST_NOTE = ('the fall towards f_s/2 = 5 Hz is the zero at z = −1 of the sampled rigid-body '
                'response to torques held over each 0.1 s step (ZOH); the Nyquist bin itself '
                '(zero to round-off) is not drawn')


def _asd_below_nyquist(x: np.ndarray, fs: float):
    """(f, ASD) of the columns of ``x`` without the DC bin and the Nyquist bin."""
    f, asd = A.psd(x, fs)
    keep = (f > 0) & (f < fs / 2 * (1 - 1e-9))
    return f[keep], asd[keep]


def fig_control(s: A.Series, loop: dict | None, sc: str, settle_s: float, path: Path,
                label: str | None = None, other_label: str = 'measurement-fed (star_tracker)') -> dict:
    """Fig. 11: the control error (true pointing error) of the run's loop and of the
    measurement-fed companion loop: (a) the whole run, where the start-up transient (the
    solar-pressure torque taken up by the integrator) sets the scale, (b) after the control
    settling time, on its own scale, (c) amplitude spectral density after settling (without
    the Nyquist bin, see :data:`NYQUIST_NOTE`). ``label`` names the run's loop (default
    'estimate-fed (<estimator>)'). Returns the y-limits of the (b) panels (tests)."""
    plt = _plt()
    label = label or f'estimate-fed ({estimator_label(s)})'
    ctrl = A.rotvec_errors(s.q_ref, s.q_true)
    fs = 1.0 / (s.t_s[1] - s.t_s[0]) if len(s.t_s) > 1 else 10.0
    mask = (s.t_s >= settle_s) & s.est_valid
    other = None
    if loop is not None and f'{sc}_control_error_rad' in loop:
        other = (loop['t_s'], loop[f'{sc}_control_error_rad'])
    fig, ax = plt.subplots(3, 3, figsize=(13, 9.5), gridspec_kw={'height_ratios': [0.8, 1, 1.1]})
    limits = {}
    for i in range(3):
        for row, sel in ((0, np.ones(len(s.t_s), bool)), (1, mask)):
            a = ax[row, i]
            if other is not None:
                mo = np.ones(len(other[0]), bool) if row == 0 else other[0] >= settle_s
                a.plot(other[0][mo], other[1][mo, i] * 1e6, lw=0.5, color='0.55', label=other_label)
            a.plot(s.t_s[sel], ctrl[sel, i] * 1e6, lw=0.7, color='C2', label=label)
            a.grid(alpha=0.3)
            if row == 0:
                a.axvspan(s.t_s[0] if len(s.t_s) else 0.0, settle_s, color='0.9', zorder=0)
                a.set_title(f'(a) SC {sc.upper()} control error, {"xyz"[i]}: whole run')
            else:
                a.set_title(f'(b) after settling (t ≥ {settle_s:g} s)')
                a.set_xlabel('t [s]')
                if sel.any():
                    a.set_xlim(settle_s, s.t_s[sel][-1])
                    vals = [ctrl[sel, i] * 1e6] + ([other[1][other[0] >= settle_s, i] * 1e6]
                                                  if other is not None else [])
                    lim = zoom_ylim(*vals, pct=0.0, pad=0.08)
                    if lim is not None:
                        a.set_ylim(*lim)
                        limits['xyz'[i]] = lim
        b = ax[2, i]
        if other is not None:
            mo = other[0] >= settle_s
            if mo.sum() > 64:
                f, asd = _asd_below_nyquist(other[1][mo], fs)
                b.loglog(f, asd[:, i], lw=0.8, color='0.55', label=other_label)
        if mask.sum() > 64:
            f, asd = _asd_below_nyquist(ctrl[mask], fs)
            b.loglog(f, asd[:, i], lw=0.8, color='C2', label=label)
        b.set_title(f'(c) amplitude spectral density, {"xyz"[i]}')
        b.set_xlabel('f [Hz]')
        b.grid(alpha=0.3, which='both')
    ax[0, 0].text(0.98, 0.95, 'shaded: settling, left out of (b), (c)', transform=ax[0, 0].transAxes,
                  ha='right', va='top', fontsize=7, color='0.4')
    ax[0, 0].set_ylabel('µrad')
    ax[1, 0].set_ylabel('µrad')
    ax[2, 0].set_ylabel('rad/√Hz')
    ax[1, 0].legend(fontsize=8)
    fig.tight_layout(rect=(0, 0.03, 1, 1))
    fig.text(0.01, 0.008, '(c): ' + NYQUIST_NOTE, fontsize=7.5, color='0.3')
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return limits


def paa_series(bag: Path, spacecraft: list[str], step_s: float) -> dict:
    """sc -> (t [s], in-plane (n, 2), out-of-plane (n, 2)) point-ahead angles of its two
    benches, from the navigation solutions of the bag."""
    d = A.load_topics(bag, [f'/sc_{sc}/navigation/solution' for sc in spacecraft])
    out = {}
    for sc in spacecraft:
        nv = d.get(f'/sc_{sc}/navigation/solution', [])
        if nv:
            out[sc] = (np.array([int(r['step']) for r in nv]) * step_s,
                       np.array([r['paa_inplane_rad'] for r in nv]),
                       np.array([r['paa_outplane_rad'] for r in nv]))
    return out


# bench 1 of spacecraft i points at (i + 1) mod 3, bench 2 at (i + 2) mod 3: the two ends of arm
# (i -> i+1) are bench 1 of i and bench 2 of i+1
PAA_END_STYLE = (dict(ls='-', marker='o', ms=4, mfc='none'), dict(ls='--', marker='x', ms=5))


def fig_paa_run(bag: Path, spacecraft: list[str], step_s: float, path: Path,
                data: dict | None = None) -> bool:
    """Point-ahead angles of the six benches during the run (from the navigation solutions):
    one column per arm with its two ends, in-plane (eq 10) and out-of-plane (eq 11), as the
    change since the start of the run in nrad, the start value of each bench in its legend.
    Both ends of an arm see the same in-plane PAA (to ~1e-14 rad) and opposite out-of-plane
    ones, and over a run the angles change by nrad of their µrad: drawn as values all six
    would lie on two or four lines. The two ends of an arm differ in line style and marker,
    the markers staggered, so that coinciding curves are both seen."""
    from gw_dynamics.framework.constants import ARM_NAMES, ARMS, SPACECRAFT
    d = paa_series(bag, spacecraft, step_s) if data is None else data
    d = {sc: v for sc, v in d.items() if len(v[0])}
    if not d:
        return False
    plt = _plt()
    fig, ax = plt.subplots(2, 3, figsize=(13, 6.2), sharex=True)
    for col, ((i, j), arm) in enumerate(zip(ARMS, ARM_NAMES)):
        ends = [(SPACECRAFT[i], 1), (SPACECRAFT[j], 2)]
        for k, (sc, bench) in enumerate(ends):
            if sc not in d:
                continue
            t, inp, out = d[sc]
            every = max(1, len(t) // 12)
            style = dict(PAA_END_STYLE[k], markevery=(k * every // 2, every), color=f'C{2 * col + k}')
            for row, v in ((0, inp[:, bench - 1]), (1, out[:, bench - 1])):
                ax[row, col].plot(t, (v - v[0]) * 1e9, lw=1.1,
                                  label=f'{sc.upper()}{bench}: {v[0] * 1e6:+.6f} µrad at t = {t[0]:g} s',
                                  **style)
        ax[0, col].set_title(f'arm {arm}: in-plane PAA (eq 10)')
        ax[1, col].set_title(f'arm {arm}: out-of-plane PAA (eq 11)')
        ax[1, col].set_xlabel('t [s]')
    for a in ax.ravel():
        a.grid(alpha=0.3)
        if a.lines:
            a.legend(fontsize=7, loc='best')
    ax[0, 0].set_ylabel('change since the start [nrad]')
    ax[1, 0].set_ylabel('change since the start [nrad]')
    fig.suptitle('point-ahead angles of the six benches during the run (both ends of an arm: '
                 'same in-plane PAA, opposite out-of-plane PAA)', fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def fig_acquisition(links: dict, path: Path) -> bool:
    """Acquisition timeline: the state of every link end over time, the three arms."""
    arms = links.get('arms', {})
    if not arms:
        return False
    plt = _plt()
    end_s = float(links.get('end_s', 0.0))
    rows = []
    for arm, a in arms.items():
        for e in a['ends']:
            rows.append((f'{arm}  {e["spacecraft"].upper()}{e["bench"]} ({e["role"][:2]})', e))
    fig, ax = plt.subplots(figsize=(12, 0.55 * len(rows) + 1.4))
    for y, (label, e) in enumerate(reversed(rows)):
        tr = e['transitions']
        for j, (t0, name, _attempt, _why) in enumerate(tr):
            t1 = tr[j + 1][0] if j + 1 < len(tr) else end_s
            ax.barh(y, max(t1 - t0, end_s * 1e-3), left=t0, height=0.7,
                    color=STATE_COLOURS.get(name, '#999999'), edgecolor='none')
    ax.set_yticks(range(len(rows)))
    ax.set_yticklabels([r[0] for r in reversed(rows)], fontsize=8)
    ax.set_xlabel('t [s]')
    ax.set_xlim(0, end_s)
    handles = [plt.Rectangle((0, 0), 1, 1, color=c) for c in STATE_COLOURS.values()]
    ax.legend(handles, list(STATE_COLOURS), ncol=5, fontsize=7, loc='upper center',
              bbox_to_anchor=(0.5, -0.25 if len(rows) > 3 else -0.4))
    ax.set_title('laser link acquisition: state of each link end')
    ax.grid(alpha=0.3, axis='x')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def _fault_label(f: dict) -> str:
    unit = {'mosa_angle': 'MOSA angle'}.get(f['unit'], f['unit'].replace('_', ' '))
    if 'thruster' in f:
        unit = f"thruster {f['thruster']}"
    if 'test_mass' in f:
        unit = f"GRS TM{f['test_mass']}"
    if f['unit'] == 'paam':
        return (f"{f['spacecraft'].upper()}: PAAM {f['bench']} stuck at "
                f"({f['value'][0] * 1e6:.3g}, {f['value'][1] * 1e6:.3g}) µrad")
    if f['unit'] == 'laser_link':
        from gw_navigation.evaluation.faults import receiver
        r = receiver(f)
        return f"{f['spacecraft'].upper()}{f['bench']}: beam cut (seen by {r[0].upper()}{r[1]})"
    return f"{f['spacecraft'].upper()}: {unit} {f['kind'].replace('_', ' ')}"


def restarts_table(restarts: list[dict]) -> list[str]:
    """The killed flight processes: when, restarted or not, the rebuild."""
    out = ['| node | ended by | at step | restarted | rebuilt from step | rejoined at step | '
           'outputs checked identical | wall time to rejoin [s] |',
           '|---|---|---|---|---|---|---|---|']
    for r in restarts:
        done = 'yes' if r.get('restarted') else f'**no**: {r.get("why", "")}'
        out.append(f'| {r["node"]} | {r["signal"]} | {r["died_at_step"]} | {done} | '
                   f'{r.get("rebuilt_from_step", "")} | {r.get("rejoined_at_step", "")} | '
                   f'{r.get("identical", "")} | {r.get("restart_wall_s", "")} |')
    return out


def faults_table(faults: dict) -> list[str]:
    """The injected faults and what the on-board FDIR made of them (summary.json faults)."""
    rows = faults.get('per_fault') or []
    if not rows:
        return []
    out = ['| fault | window [s] | detected by | latency [s] | isolated at [s] | recovered at [s] | '
           'peak estimation error (before) [µrad] | peak pointing error (before) [µrad] |',
           '|---|---|---|---|---|---|---|---|']
    for r in rows:
        f = r['fault']
        end = '' if f['end_s'] is None else f'{f["end_s"]:g}'
        peaks = []
        for key in ('estimation_error', 'pointing_error'):
            e = r.get(key) or {}
            peak = '' if e.get('peak_rad') is None else f'{e["peak_rad"] * 1e6:.3g}'
            nom = '' if e.get('nominal_rad') is None else f' ({e["nominal_rad"] * 1e6:.2g})'
            peaks.append(peak + nom)
        label = _fault_label(f)
        em = (r.get('emission_error') or {}).get('peak_rad')
        if em is not None:
            label += f' (its beam mispointed by {em * 1e6:.3g} µrad)'
        out.append(f'| {label} | {f["start_s"]:g}–{end or "end"} | '
                   f'{(r.get("check") or "**not detected**").replace("_", " ")} | '
                   f'{"" if r.get("latency_s") is None else r["latency_s"]} | '
                   f'{"" if r.get("isolated_s") is None else r["isolated_s"]} | '
                   f'{"" if r.get("recovered_s") is None else r["recovered_s"]} | '
                   f'{peaks[0]} | {peaks[1]} |')
    for sc, evs in (faults.get('consequences') or {}).items():
        for e in evs:
            out.append(f'| {sc.upper()}: {e["unit"].replace("_", " ")} {e["kind"]} '
                       f'(a consequence of a remote fault) | {e["t_s"]} | {e["check"]} | | | | | |')
    for sc, evs in (faults.get('unexpected') or {}).items():
        for e in evs:
            out.append(f'| {sc.upper()}: **unexpected** {e["unit"]} {e["kind"]} | {e["t_s"]} | '
                       f'{e["check"]} | | | | | |')
    return out


def fig_faults(faults: dict, errors: dict, end_s: float, path: Path) -> bool:
    """Fault timeline: each injected fault's window with its detection (triangle) and
    recovery (circle), unexpected onsets (crosses); below, the attitude estimation error
    of each faulted spacecraft with the windows shaded."""
    rows = faults.get('per_fault') or []
    if not rows:
        return False
    plt = _plt()
    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(12, 0.45 * len(rows) + 4.2), sharex=True,
                                  gridspec_kw={'height_ratios': [max(1.0, 0.3 * len(rows)), 1.6]})
    for y, r in enumerate(reversed(rows)):
        f = r['fault']
        t1 = f['end_s'] if f['end_s'] is not None else end_s
        ax.barh(y, max(t1 - f['start_s'], end_s * 2e-3), left=f['start_s'], height=0.6,
                color='#f4a261', edgecolor='none')
        if r.get('detected_s') is not None:
            ax.plot(r['detected_s'], y, 'v', color='#c0392b', ms=8)
        if r.get('recovered_s') is not None:
            ax.plot(r['recovered_s'], y, 'o', color='#2a9d8f', ms=6)
    extra = [e for evs in (faults.get('unexpected') or {}).values() for e in evs]
    for e in extra:
        ax.plot(e['t_s'], -0.8, 'x', color='k', ms=7)
    knock = [e for evs in (faults.get('consequences') or {}).values() for e in evs]
    for e in knock:
        ax.plot(e['t_s'], -0.8, 'o', mfc='none', color='#6c757d', ms=7)
    extra = extra + knock
    ax.set_yticks(range(len(rows)))
    ax.set_yticklabels([_fault_label(r['fault']) for r in reversed(rows)], fontsize=8)
    ax.set_ylim(-1.3 if extra else -0.6, len(rows) - 0.4)
    handles = [plt.Rectangle((0, 0), 1, 1, color='#f4a261'),
               plt.Line2D([], [], marker='v', color='#c0392b', ls=''),
               plt.Line2D([], [], marker='o', color='#2a9d8f', ls='')]
    names = ['fault active (truth)', 'detected / isolated on board', 'recovered']
    if any(e not in knock for e in extra):
        handles.append(plt.Line2D([], [], marker='x', color='k', ls=''))
        names.append('unexpected detection')
    if knock:
        handles.append(plt.Line2D([], [], marker='o', mfc='none', color='#6c757d', ls=''))
        names.append('consequence of a remote fault')
    ax.legend(handles, names, fontsize=8, loc='upper left', ncol=len(names))
    ax.set_title('faults injected and the on-board FDIR')
    ax.grid(alpha=0.3, axis='x')
    for sc, (t, err) in errors.items():
        ax2.semilogy(t, np.maximum(err, 1e-10) * 1e6, lw=0.7, label=f'SC {sc.upper()}')
    for r in rows:
        f = r['fault']
        ax2.axvspan(f['start_s'], f['end_s'] if f['end_s'] is not None else end_s,
                    color='#f4a261', alpha=0.15, lw=0)
    ax2.set_ylabel('attitude estimation error [µrad]')
    ax2.set_xlabel('t [s]')
    ax2.set_xlim(0, end_s)
    ax2.grid(alpha=0.3, which='both')
    if errors:
        ax2.legend(fontsize=8, loc='upper left')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def is_replay(summary: dict) -> bool:
    """Whether a summary is a replay's (gw_replay writes ``kind: replay``): its estimators
    ran open loop on the recorded inputs, its plant truth (and so its control error) is the
    recorded run's."""
    return isinstance(summary, dict) and summary.get('kind') == 'replay'


def _recorded_metrics(summary: dict) -> dict:
    """The recorded run's metrics a replay can name: its own ``metrics_recorded`` (the
    recording over the replayed span), else the source run's summary.json."""
    m = summary.get('metrics_recorded')
    if isinstance(m, dict) and m.get('spacecraft'):
        return m
    src = summary.get('source_run')
    if src:
        try:
            m = json.loads((Path(src) / 'summary.json').read_text()).get('metrics') or {}
            if isinstance(m, dict) and m.get('spacecraft'):
                return m
        except (OSError, ValueError):
            pass
    return {}


def recorded_estimator(summary: dict, sc: str) -> str:
    """The estimator that closed the recorded loop of a replay's spacecraft ('mekf', ...),
    or 'the recorded estimator' when nothing says which."""
    rec = (_recorded_metrics(summary).get('spacecraft') or {}).get(sc) or {}
    if rec.get('estimator_name'):
        return str(rec['estimator_name'])
    nodes = summary.get('nodes') or []
    if f'/sc_{sc}/navigation' not in nodes:     # navigation not replayed: the bag's is recorded
        m = ((summary.get('metrics') or {}).get('spacecraft') or {}).get(sc) or {}
        if m.get('estimator_name'):
            return str(m['estimator_name'])
    return 'the recorded estimator'


def replayed_nodes(summary: dict) -> list[str]:
    """The nodes a replay ran live ('/sc_a/navigation', ...); [] for a run."""
    if not is_replay(summary):
        return []
    return [n for n in summary.get('nodes') or [] if isinstance(n, str)]


def run_labels(summary: dict, sc: str, estimator: str) -> dict:
    """What the report calls the estimator and the loop of a spacecraft: ``where`` the
    estimator ran, the name of the ``loop`` whose control error the bag holds, and whether
    the estimate is a ``replay``'s. A run's estimator ran 'in the loop', its loop is
    'estimate-fed'. In a replay the navigation node of a replayed spacecraft was 'replayed
    open loop on the recorded inputs', and the control error is the recorded run's loop,
    named by the recorded estimator (or, with the plant replayed too, the replayed plant
    driven by the recorded commands); a spacecraft whose navigation was not replayed shows
    the recorded estimate ('in the loop, as recorded')."""
    nodes = replayed_nodes(summary)
    if not is_replay(summary):
        return {'replay': False, 'where': 'in the loop', 'loop': f'estimate-fed ({estimator})'}
    rec = recorded_estimator(summary, sc)
    if f'/sc_{sc}/plant' in nodes:
        loop = f'replayed plant on the recorded commands (open loop; recorded loop closed by {rec})'
    else:
        loop = f'recorded loop ({rec}, as recorded)'
    if f'/sc_{sc}/navigation' in nodes:
        return {'replay': True, 'where': 'replayed open loop on the recorded inputs', 'loop': loop}
    return {'replay': False, 'where': 'in the loop, as recorded', 'loop': loop}


def _fmt(x, p=3):
    return '—' if not isinstance(x, (int, float)) or isinstance(x, bool) or not np.isfinite(x) \
        else f'{x:.{p}e}'


def _pct(x):
    return '—' if not isinstance(x, (int, float)) or isinstance(x, bool) or not np.isfinite(x) \
        else f'{100 * x:.2f} %'


def table2(metrics: dict, where: dict | None = None) -> list[str]:
    """Table 2 rows; ``where``: sc -> where its estimator ran (default 'in the loop')."""
    lines = ['| SC | estimator | quantity | x | y | z |', '|---|---|---|---|---|---|']
    for sc, m in metrics.get('spacecraft', {}).items():
        name = m.get('estimator_name', 'mekf')
        at = (where or {}).get(sc, 'in the loop')
        lines.append(f'| {sc.upper()} | star tracker | ē_m [rad] | ' +
                     ' | '.join(_fmt(v) for v in m['e_m_rad']) + ' |')
        lines.append(f'| {sc.upper()} | **{name}** ({at}) | ē_e [rad] | ' +
                     ' | '.join(_fmt(v) for v in m['e_e_rad']) + ' |')
        lines.append(f'| {sc.upper()} | **{name}** ({at}) | ERR | ' +
                     ' | '.join(_pct(v) for v in m['err']) + ' |')
        for b, bm in m.get('baselines', {}).items():
            if b == 'star_tracker':
                continue
            lines.append(f'| {sc.upper()} | {b} (replayed) | ē_e [rad] | ' +
                         ' | '.join(_fmt(v) for v in bm['e_e_rad']) + ' |')
            lines.append(f'| {sc.upper()} | {b} (replayed) | ERR | ' +
                         ' | '.join(_pct(v) for v in bm['err']) + ' |')
    return lines


MID_BAND = '0.01-0.1 Hz'


def control_table(metrics: dict, summary: dict | None = None) -> list[str]:
    lines = ['| SC | loop | rms x [rad] | rms y [rad] | rms z [rad] | '
             f'rms {MID_BAND} x / y / z [rad] | MOSA2 rms [rad] |',
             '|---|---|---|---|---|---|---|']

    def row(sc, label, c, mo):
        band = c.get('band_rms_rad', {}).get(MID_BAND)
        b = ' / '.join(_fmt(v, 2) for v in band) if band else '—'
        return (f'| {sc.upper()} | {label} | ' + ' | '.join(_fmt(v) for v in c['rms_rad']) +
                f' | {b} | {_fmt((mo.get("rms_rad") or [None])[0])} |')
    loops = metrics.get('loops', {})
    for sc, m in metrics.get('spacecraft', {}).items():
        c = m.get('control_error', {})
        if c:
            label = run_labels(summary or {}, sc, m.get('estimator_name', ''))['loop']
            lines.append(row(sc, label, c, m.get('mosa2_control_error', {})))
        for est, lp in loops.items():
            lc = lp['spacecraft'].get(sc, {})
            if lc.get('control_error'):
                label = 'measurement-fed' if est == 'star_tracker' else 'companion'
                lines.append(row(sc, f'{label} ({est})', lc['control_error'],
                                 lc.get('mosa2_control_error', {})))
    return lines


def _urad(values, p: int = 3) -> str:
    """'a/b/c µrad' of a list of radians ('—' for what is missing), in mrad or rad when the
    largest is 1 mrad or 1 rad and more (a slew's control error)."""
    try:
        ok = [abs(v) for v in values if isinstance(v, (int, float)) and np.isfinite(v)]
        big = max(ok) if ok else 0.0
        scale, unit = (1.0, 'rad') if big >= 1.0 else (1e3, 'mrad') if big >= 1e-3 else (1e6, 'µrad')
        return '/'.join(f'{v * scale:#.{p}g}'.rstrip('.') if isinstance(v, (int, float))
                        and np.isfinite(v) else '—' for v in values) + f' {unit}'
    except TypeError:
        return '—'


def _pcts(values) -> str:
    try:
        return '/'.join(f'{100 * v:.2f}' if isinstance(v, (int, float)) and np.isfinite(v) else '—'
                        for v in values) + ' %'
    except TypeError:
        return '—'


def key_results(summary: dict) -> list[str]:
    """The few lines to print at the end of a run, from its summary: per spacecraft the
    paper's Table 2 row of the estimator that ran (ē_m, ē_e, ERR per axis), its NEES (mean,
    the 95 % band, whether inside), the control error (rms per axis, and the
    measurement-fed loop's), then the laser links and the messages published against
    recorded (lost ones named). A summary with missing or partial metrics gives what it has
    (``metrics`` {'error': ...} is said); it never raises."""
    lines: list[str] = []
    if not isinstance(summary, dict):
        return ['key results: no summary']
    metrics = summary.get('metrics')
    metrics = metrics if isinstance(metrics, dict) else {}

    def attempt(fn):
        try:
            fn()
        except Exception as exc:  # noqa: BLE001 - a malformed entry: said, the rest printed
            lines.append(f'  (a metric could not be read: {type(exc).__name__}: {exc})')
    if 'error' in metrics:
        lines.append(f'metrics: not computed ({metrics["error"]})')
    elif not metrics:
        lines.append('metrics: none in the summary (scripts/report.sh RUN_DIR --recompute '
                     'computes them)')
    else:
        def head():
            settle, c_settle = metrics.get('settle_s'), metrics.get('control_settle_s')
            if settle is not None:
                lines.append(f'key results (estimators after {float(settle):g} s'
                             + (f', control after {float(c_settle):g} s' if c_settle is not None
                                else '') + '):')
        attempt(head)
    scs = metrics.get('spacecraft') if isinstance(metrics.get('spacecraft'), dict) else {}
    loops = metrics.get('loops') if isinstance(metrics.get('loops'), dict) else {}
    for sc, m in scs.items():
        if not isinstance(m, dict):
            continue

        def sc_lines(sc=sc, m=m):
            name = m.get('estimator_name', '?')
            where = run_labels(summary, sc, name)['where']
            parts = []
            if 'e_m_rad' in m:
                parts.append(f'ē_m {_urad(m["e_m_rad"])}')
            if 'e_e_rad' in m:
                parts.append(f'ē_e {_urad(m["e_e_rad"])}')
            if 'err' in m:
                parts.append(f'ERR {_pcts(m["err"])}')
            lines.append(f'SC {str(sc).upper()} {name} ({where}): ' + (', '.join(parts) or 'no statistics'))
            n = m.get('nees_attitude') or {}
            if isinstance(n, dict) and 'mean' in n:
                band = n.get('band_95') or [float('nan'), float('nan')]
                inside = n.get('within_band')
                src = {'filter': ", the filter's own", 'series': ', estimated'}.get(
                    n.get('band_from'), '')
                lines.append(f'  NEES {float(n["mean"]):.2f} (3 dof; 95 % band {float(band[0]):.2f}–'
                             f'{float(band[1]):.2f} for N_eff {_neff(n.get("n_effective"))}{src}): '
                             + ('inside' if inside else 'OUTSIDE' if inside is not None else '?'))
            c = (m.get('control_error') or {}).get('rms_rad')
            if c:
                label = run_labels(summary, sc, name)['loop']
                ctl = f'  control error rms {_urad(c)}, {label}'
                for est, lp in loops.items():
                    lc = ((lp or {}).get('spacecraft') or {}).get(sc) or {}
                    r = (lc.get('control_error') or {}).get('rms_rad')
                    if r:
                        kind = 'measurement-fed' if est == 'star_tracker' else 'companion'
                        ctl += f'; {_urad(r)}, {kind} ({est})'
                lines.append(ctl)
        attempt(sc_lines)

    def link_lines():
        links = summary.get('links') or metrics.get('links') or {}
        for arm, a in (links.get('arms') or {}).items():
            est = a.get('established_s')
            lines.append(f'link {arm}: ' + (f'acquired at {float(est):.1f} s, '
                                            f'{"held" if a.get("held") else "NOT held"}'
                                            if a.get('acquired') else 'NOT acquired'))
    attempt(link_lines)

    def message_lines():
        bag = summary.get('bag')
        if not isinstance(bag, dict):
            return
        if 'error' in bag:
            lines.append(f'messages: no bag ({bag["error"]})')
            return
        topics = bag.get('topics') or {}
        pub = sum(int(i['published']) for i in topics.values()
                  if isinstance(i, dict) and i.get('published') is not None)
        rec = sum(int(i.get('recorded') or 0) for i in topics.values() if isinstance(i, dict))
        unknown = [t for t, i in topics.items() if isinstance(i, dict) and i.get('published') is None]
        lost = bag.get('lost') or {t: int(i['published']) - int(i.get('recorded') or 0)
                                   for t, i in topics.items() if isinstance(i, dict)
                                   and i.get('published') is not None
                                   and int(i['published']) != int(i.get('recorded') or 0)}
        text = f'messages: {rec} recorded of {pub} published'
        if unknown:
            text += f' ({len(unknown)} topic(s) with an unknown published count)'
        text += '; lost: ' + (', '.join(f'{t} {n}' for t, n in sorted(lost.items())) if lost else 'none')
        lines.append(text)
    attempt(message_lines)
    return lines


def _value(v) -> str:
    if isinstance(v, (list, tuple)):
        if len(v) > 6:
            a = np.asarray(v, dtype=float)
            return f'{len(a)} values, rms {np.sqrt(np.mean(a * a)):.3g}'
        return '[' + ', '.join(f'{x:.4g}' for x in v) + ']'
    return f'{v:.6g}' if isinstance(v, float) else str(v)


def dispersions_table(drawn: dict) -> list[str]:
    """The truth drawn for this run (summary ``dispersions``): per entry its parameter, the
    nominal value the flight software knows and each spacecraft's drawn value."""
    scs = [sc for sc, d in drawn.items() if d]
    if not scs:
        return []
    names = sorted({n for sc in scs for n in drawn[sc]})
    lines = ['| entry (group) | parameter | nominal (on board) | 1-sigma | '
             + ' | '.join(f'SC {sc.upper()}' for sc in scs) + ' |',
             '|---|---|---|---|' + '---|' * len(scs)]
    for n in names:
        d0 = next(drawn[sc][n] for sc in scs if n in drawn[sc])
        sig = _value(d0['sigma']) + (' (relative)' if d0['relative'] else '') + \
            (' uniform' if d0['dist'] == 'uniform' else '')
        lines.append(f'| {n} ({d0["group"]}) | `{d0["param"]}` | {_value(d0["nominal"])} | {sig} | '
                     + ' | '.join(_value(drawn[sc][n]['value']) if n in drawn[sc] else '—'
                                  for sc in scs) + ' |')
    return lines


def links_table(links: dict) -> list[str]:
    lines = ['| arm | acquired | held | established [s] | end | stages reached [s] | QPD residual [rad] | arriving offset [rad] |',
             '|---|---|---|---|---|---|---|---|']
    for arm, a in links.get('arms', {}).items():
        est = '—' if a['established_s'] is None else f'{a["established_s"]:.1f}'
        for e in a['ends']:
            st = ', '.join(f'{k} {v:.0f}' for k, v in e['stages_s'].items())
            lines.append(f'| {arm} | {a["acquired"]} | {a["held"]} | {est} | '
                         f'{e["spacecraft"].upper()}{e["bench"]} {e["role"]} (attempt {e.get("attempts", 1)}) | '
                         f'{st} | {_fmt(e["qpd_residual_rad"], 2)} | {_fmt(e["arriving_offset_rad"], 2)} |')
    return lines


CAPTIONS = {
    'fig9': 'Fig. 9: attitude relative to the desired attitude, measured (star tracker), true and '
            'estimated; the enlarged view zooms in time and in value (the range of the true and '
            'estimated angles), the measurement mostly off its scale (its rms is written above it).',
    'fig10': 'Fig. 10: measurement and estimation errors; the enlarged view zooms in time and in '
             'value (the range of the estimation error).',
    'fig11': 'Fig. 11: control error of the loop (true pointing error), (a) the whole run with its '
             'start-up transient, (b) after the control settling time, (c) its amplitude spectral '
             'density; in (c) ' + NYQUIST_NOTE + '.',
    'estimators': 'Estimators: ASD of each estimator\'s error (top) and relative to the one of the '
                  'series (bottom: 1 is the same), every baseline replayed on the recorded inputs.',
}


def _sc_figures_task(run_dir: str, sc: str, step_s: float, settle: float, c_settle: float,
                     labels: dict, min_steps: int, quiet: bool, t0: float) -> dict:
    """The figures of one spacecraft (Figs 9-11, estimators) from the series the metrics
    cached (or the bag, if they did not): in a worker process or the caller's. -> {'figs':
    file names, 'paa': (t, in-plane, out-of-plane) or None, 'from': 'cache' or 'bag'}."""
    prog = Progress('report', quiet, t0)
    run_dir = Path(run_dir)
    bag, out = run_dir / 'bag', run_dir / 'report'
    cached = A.load_series_cache(run_dir, sc, bag, min_steps)
    if cached is not None:
        s, paa, source = cached[0], cached[1], 'cache'
    else:
        prog(f'SC {sc.upper()}: reading its series from the bag (no series cached by the metrics '
             'for this bag)')
        d = A.load_topics(bag, A.spacecraft_topics(sc)[:3], copy=False)
        s = A.spacecraft_series(bag, sc, step_s, data=d)
        nv = d.get(f'/sc_{sc}/navigation/solution', [])
        paa, source = None, 'bag'
        if nv:
            k, inp, outp = A.paa_of(nv)
            paa = (k * step_s, inp, outp)
    if s is None:
        return {'figs': [], 'paa': paa, 'from': source}
    replay = labels.get('replay', False)
    prog(f'SC {sc.upper()}: Figs 9-11' + (', estimators' if (run_dir / f'estimators_{sc}.npz').is_file()
                                          else '') + f' (series from the {source})')
    figs = []
    fig_attitude(s, sc, out / f'fig9_attitude_{sc}.png', replay=replay)
    fig_errors(s, sc, out / f'fig10_errors_{sc}.png', replay=replay)
    loop = None
    if (run_dir / 'loop_star_tracker.npz').is_file():
        loop = dict(np.load(run_dir / 'loop_star_tracker.npz'))
    fig_control(s, loop, sc, c_settle, out / f'fig11_control_{sc}.png', label=labels.get('loop'))
    figs += [f'fig9_attitude_{sc}.png', f'fig10_errors_{sc}.png', f'fig11_control_{sc}.png']
    ef = run_dir / f'estimators_{sc}.npz'
    if ef.is_file():
        with np.load(ef) as z:
            reps = {k[:-2]: (z[k], z[k[:-2] + '_valid']) for k in z.files if k.endswith('_q')}
        fig_estimators(s, reps, sc, settle, out / f'estimators_{sc}.png', replay=replay)
        figs.append(f'estimators_{sc}.png')
    return {'figs': figs, 'paa': paa, 'from': source}


def _health_task(bag: str, step_ns: int, per_step: list[str]) -> dict:
    return bag_health(Path(bag), step_ns, per_step)


def _rtf_line(summary: dict) -> str:
    """'simulated S s in W s wall (real-time factor ...)' of the summary's own timing: the
    overall factor (start-up and bag included) and the stepping loop's (what the progress
    lines of gw_run and gw_replay show)."""
    sim, wall = summary.get('sim_s'), summary.get('wall_s')
    rtf = summary.get('real_time_factor')
    loop = summary.get('loop_real_time_factor')
    if loop is None and summary.get('loop_wall_s') and sim:
        loop = round(float(sim) / float(summary['loop_wall_s']), 3)
    what = 'replayed' if is_replay(summary) else 'simulated'
    text = f'{what} {sim} s in {wall} s wall (real-time factor {rtf}x'
    if loop is not None:
        text += f' overall, {loop}x in the stepping loop'
    return text + ')'


class ReportInputError(ValueError):
    """The run directory cannot be reported on (no summary.json, no bag)."""


def make_report(run_dir: Path, recompute: bool = False, spacecraft: list[str] | None = None,
                quiet: bool = False, workers: int | None = None) -> Path:
    """RUN/report/: figures and report.md of a run (or of a replay: its summary says
    ``kind: replay``, and the report says what ran open loop and what is recorded).

    The metrics are summary.json's (computed when the run ended), recomputed from the bag
    when they are missing or ``recompute``; the figures use the series the metrics cached
    (RUN/.run/evaluation/) when they belong to this bag, and the baselines and companion
    loops the metrics saved (RUN/estimators_*.npz, RUN/loop_*.npz): nothing is computed
    twice. The bag's health check and each spacecraft's figures run in up to ``workers``
    processes (default: the usable CPUs). A line per phase goes to stderr unless ``quiet``."""
    prog = Progress('report', quiet)
    run_dir = Path(run_dir)
    summary_path = run_dir / 'summary.json'
    try:
        summary = json.loads(summary_path.read_text())
    except (OSError, ValueError) as exc:
        raise ReportInputError(f'cannot read {summary_path}: {exc}') from None
    bag = run_dir / 'bag'
    if not (bag / 'metadata.yaml').is_file():
        raise ReportInputError(f'no bag in {bag} (metadata.yaml missing; scripts/bag_recover.sh '
                               f'{run_dir} rebuilds it from the shards)')
    # a summary.json and a bag of two different runs (one copied over the other's) would
    # give a report of neither: each carries its run's identity
    from gw_dynamics.bag.shards import bag_custom_data
    bag_id = bag_custom_data(bag).get('gw_pointing.run_id')      # BagMetadataError: named
    if bag_id and summary.get('run_id') and bag_id != summary['run_id']:
        raise ReportInputError(f'{summary_path} is of run {summary["run_id"]}, but the bag in '
                               f'{bag} of run {bag_id} (its metadata.yaml): a report needs '
                               'the two of one run')
    step_s = summary['step_ns'] / 1e9
    replay = is_replay(summary)
    # what the report is computed from: a damaged bag is said in the report, in summary.json
    # (report_input) and in the exit status of scripts/report.sh
    from gw_dynamics.bag.shards import per_step_topics
    per_step = per_step_topics(summary.get('spacecraft', []))
    run_s = float(summary.get('sim_s') or 0.0)
    source = f'summary.json (computed when the {"replay" if is_replay(summary) else "run"} ended)'
    recomputed_error = ''
    need_metrics = recompute or not summary.get('metrics') or 'error' in summary.get('metrics', {})
    health = None
    if need_metrics:
        prog(f'report of {run_dir}: checking the bag ({bag}) before computing the metrics')
        health = bag_health(bag, int(summary['step_ns']), per_step)
    if need_metrics:
        old = summary.get('metrics')
        if old and 'error' not in old and not health['complete'] and \
                'metrics_at_run_end' not in summary:
            summary['metrics_at_run_end'] = old      # of the complete data: kept, not lost
        try:
            prog('computing the metrics from the bag')
            summary['metrics'] = A.run_metrics(run_dir, summary, quiet=quiet, workers=workers)
            source = 'the bag, recomputed now'
        except Exception as exc:  # noqa: BLE001 - a damaged bag: said, not a traceback
            if health['complete']:
                raise
            recomputed_error = f'{type(exc).__name__}: {exc}'
            summary['metrics'] = {'error': f'not computable from the damaged bag: '
                                           f'{recomputed_error}'}
        if 'links' in summary['metrics']:
            summary['links'] = summary['metrics'].pop('links')
        if 'faults' in summary['metrics']:
            summary['faults'] = dict(summary.get('faults') or {}, **summary['metrics'].pop('faults'))
    metrics = summary['metrics']
    out = run_dir / 'report'
    out.mkdir(exist_ok=True)
    settle = float(metrics.get('settle_s', 0.0))
    c_settle = float(metrics.get('control_settle_s', settle))
    scs = spacecraft or list(metrics.get('spacecraft', {}))
    min_steps = int(summary.get('steps_done') or summary.get('n_steps') or 0)
    labels = {}
    for sc in scs:
        name = (metrics.get('spacecraft', {}).get(sc) or {}).get('estimator_name', '')
        labels[sc] = run_labels(summary, sc, name)
    # the figures of each spacecraft (and the bag's health check, unless done above) are
    # independent: in worker processes, which find the tasks by module name (also when this
    # file runs as __main__, python -m ...report)
    import importlib
    me = importlib.import_module('gw_navigation.evaluation.report')
    tasks = [] if health is not None else [('bag health', me._health_task,
                                            (str(bag), int(summary['step_ns']), per_step), {})]
    tasks += [(f'sc {sc}', me._sc_figures_task,
               (str(run_dir), sc, step_s, settle, c_settle, labels[sc], min_steps, quiet,
                prog.t0), {}) for sc in scs]

    def done(key, res):
        if key == 'bag health':
            prog(f'bag checked: {res["messages_readable"]} messages, '
                 + ('intact' if res['complete'] else 'damaged or partial'))
        else:
            prog(f'SC {key[3:].upper()}: {len(res["figs"])} figures done')
    prog('figures of ' + ', '.join(f'SC {sc.upper()}' for sc in scs)
         + ('' if health is not None else ' and the bag check') + f', up to '
         f'{workers or A.usable_cpus()} processes')
    res = A.run_tasks(tasks, workers, done)
    if health is None:
        health = res['bag health']
    partial = health['readable_s'] < run_s - step_s / 2
    summary['report_input'] = dict(health, metrics_from=source, run_sim_s=run_s)
    atomic_write_text(summary_path, json.dumps(summary, indent=1) + '\n')   # whole or not at all
    md = [f'# gw-pointing {"replay" if replay else "run"} report: {summary.get("scenario")} '
          f'(seed {summary.get("seed")})', '']
    if replay:
        nodes = ', '.join(summary.get('nodes') or []) or '?'
        md += [f'- replay of {summary.get("source_run") or summary.get("source_bag")}: '
               f'{"the node" if len(summary.get("nodes") or []) == 1 else "the nodes"} '
               f'{nodes} ran live, **open loop**, on the recorded inputs (every other topic is '
               'the recording\'s); ' + _rtf_line(summary) + f', status **{summary.get("status")}**']
        if summary.get('identical') is not None:
            md.append(f'- outputs {"bit-identical to" if summary["identical"] else "DIFFERENT from"} '
                      'the recording')
    else:
        md.append(f'- {_rtf_line(summary)}, layout {summary.get("layout")}, '
                  f'status **{summary.get("status")}**')
    md.append(f'- estimator statistics after {settle:g} s, control statistics after {c_settle:g} s')
    if health['complete'] and not partial:
        md += [f'- computed from: {bag} ({health["messages_readable"]} messages, intact); '
               f'metrics from {source}', '']
    else:
        md += ['', f'> **The bag is damaged or partial**: {"; ".join(health["problems"]) or "it ends early"}. '
               f'Every topic is complete for {health["complete_steps"]} steps '
               f'({health["readable_s"]:.1f} s of the run\'s {run_s:.1f} s); the figures show '
               'what is readable. ' + (
                   f'The metrics are those of {source}, from the complete data, not from this '
                   'bag (`scripts/report.sh --recompute` computes them from what is readable).'
                   if 'ended' in source else
                   f'The metrics were recomputed from the readable {health["readable_s"]:.1f} s.'
                   if not recomputed_error else
                   f'The metrics could not be recomputed from it ({recomputed_error}).'), '']
    disp = dispersions_table(summary.get('dispersions') or {})
    if disp:
        md += ['## The truth of this run (dispersions drawn from the seed)', '',
               'What the universe is; navigation and DFACS know the nominal values only.', ''] \
            + disp + ['']
    if metrics.get('spacecraft'):
        md += ['## Estimator performance (paper Table 2, eq 44)', '']
        where = {sc: run_labels(summary, sc, m.get('estimator_name', ''))['where']
                 for sc, m in metrics['spacecraft'].items()}
        live = [sc.upper() for sc, w in where.items() if w.startswith('replayed')]
        if replay:
            md += [(f'The estimator of SC {", ".join(live)} was **replayed open loop on the recorded '
                    'inputs** (the recording\'s sensor frames and commands): it did not close the '
                    'loop. ' if live else 'No navigation node was replayed. ')
                   + 'The other rows are the recording\'s.', '']
        md += table2(metrics, where) + ['']
        md += ['Paper (Table 2): ē_m 4.99/5.02/5.01e-6 rad, ē_e 8.96/9.57/9.17e-7 rad, '
               'ERR 82.04/80.94/81.70 %.', '']
        md += ['### Filter consistency (attitude NEES, 3 dof)', '',
               'The 95 % band of a run\'s mean NEES is that of its effective sample count '
               'N_eff: from the filter\'s own error dynamics (`filter`: what its gains and '
               'covariances say the autocorrelation of a consistent filter\'s NEES is, '
               'gw_navigation.evaluation.nees_model), or estimated from the NEES series '
               '(`series`, biased high at these counts: too narrow a band), with that estimate '
               'beside it.', '',
               '| SC | mean NEES | 95 % band | N_eff | band from | N_eff estimated from the series | within |',
               '|---|---|---|---|---|---|---|']
        for sc, m in metrics['spacecraft'].items():
            n = m.get('nees_attitude') or {}
            if n:
                md.append(f'| {sc.upper()} | {n["mean"]:.2f} | {n["band_95"][0]:.2f}–{n["band_95"][1]:.2f} '
                          f'| {_neff(n["n_effective"])} | {n.get("band_from", "series")} '
                          f'| {n.get("n_effective_series", n["n_effective"])} | {n["within_band"]} |')
        md += ['', '## Control error (paper Fig. 11)', '']
        if replay:
            recs = sorted({recorded_estimator(summary, sc) for sc in metrics['spacecraft']})
            md += ['A replay is open loop: the attitude truth is the recording\'s, so this is the '
                   f'control error of the **recorded run\'s loop** (closed by {", ".join(recs)}), '
                   'not of the replayed estimator.', '']
        md += control_table(metrics, summary) + ['']
        md += ['In the spectra of Fig. 11 ' + NYQUIST_NOTE + '.', '']
    shown = [f.split('_')[0] for sc in scs for f in res[f'sc {sc}']['figs']]
    if shown:
        md += ['## How to read the figures', ''] + \
              [f'- {CAPTIONS[k]}' for k in CAPTIONS if k in shown] + ['']
    for sc in scs:
        figs = res[f'sc {sc}']['figs']
        if not figs:
            continue
        md += [f'## Spacecraft {sc.upper()}', ''] + [f'![{f}]({f})' for f in figs] + ['']
    paa = {sc: res[f'sc {sc}']['paa'] for sc in scs if res[f'sc {sc}']['paa'] is not None}
    rest = [sc for sc in summary.get('spacecraft', []) if sc not in paa]
    for sc in list(rest):
        cached = A.load_series_cache(run_dir, sc, bag, min_steps)
        if cached is not None and cached[1] is not None:
            paa[sc] = cached[1]
            rest.remove(sc)
    if rest:
        prog(f'point-ahead angles of SC {", ".join(s.upper() for s in rest)}: reading the bag')
        paa.update(paa_series(bag, rest, step_s))
    prog('point-ahead angles and acquisition figures, report.md')
    if fig_paa_run(bag, summary.get('spacecraft', []), step_s, out / 'paa_run.png', data=paa):
        md += ['## Point-ahead angles during the run', '', '![paa_run](paa_run.png)', '',
               '*Point-ahead angles of the six benches, per arm, as the change since the start '
               '(the start values in the legends): both ends of an arm see the same in-plane '
               'angle and opposite out-of-plane ones; the two ends differ in line style and '
               'marker.*', '']
    faults = summary.get('faults') or {}
    if faults.get('per_fault'):
        prog('fault timeline')
        errors = {}
        from gw_navigation.evaluation.faults import seen_on
        for sc in sorted({seen_on(r['fault']) for r in faults['per_fault']}):
            cached = A.load_series_cache(run_dir, sc, bag, min_steps)
            ser = cached[0] if cached is not None else A.spacecraft_series(bag, sc, step_s)
            if ser is not None:
                ok = np.asarray(ser.est_valid, bool)
                errors[sc] = (ser.t_s[ok], np.linalg.norm(
                    A.rotvec_errors(ser.q_true[ok], ser.q_est[ok]), axis=1))
        fig_faults(faults, errors, run_s, out / 'fault_timeline.png')
        md += ['## Faults and on-board FDIR', '',
               'Faults injected by the truth (the schedule in summary.json `faults.injected`), '
               'matched with the events navigation published on `/sc_X/fdir/events`.', ''] + \
            faults_table(faults) + ['', '![fault timeline](fault_timeline.png)', '']
    if faults.get('restarts'):
        md += ['## Flight processes killed and restarted', '',
               'Each death of a navigation or DFACS process (summary.json `faults.restarts`): '
               'the supervisor restarted it and it rebuilt its state from its last checkpoint, '
               'its recomputed outputs checked against what its earlier life recorded.', ''] + \
            restarts_table(faults['restarts']) + ['']
    links = summary.get('links')
    if links:
        fig_acquisition(links, out / 'acquisition_timeline.png')
        md += ['## Laser link acquisition', ''] + links_table(links) + \
              ['', '![acquisition timeline](acquisition_timeline.png)', '']
    rep = out / 'report.md'
    atomic_write_text(rep, '\n'.join(md) + '\n')
    prog(f'report done: {rep}')
    return rep


def main(argv: list[str] | None = None) -> int:
    ap = cli.parser('report', 'Report of a run (or of a replay), from its bag and summary.json: '
                    "the paper's Figs 9-11 and Table 2, the estimator comparison, the "
                    'point-ahead angles seen during the run and the acquisition timeline, as '
                    'PNG figures and report.md in RUN_DIR/report/.',
                    'It says what it was computed from: a damaged or partial bag is said in '
                    'report.md, in summary.json (report_input) and by exit status 3.')
    ap.add_argument('run_dir', type=Path, help='a run directory (holding bag/ and summary.json)')
    ap.add_argument('--recompute', action='store_true',
                    help='recompute the metrics from the bag (baselines replayed, companion '
                    'loops re-run) and rewrite them into summary.json')
    ap.add_argument('--spacecraft', default=None, help='subset for the per-SC figures, e.g. a')
    args = ap.parse_args(sys.argv[1:] if argv is None else argv)
    try:
        sc = spacecraft_list(args.spacecraft) if args.spacecraft else None
    except ValueError as exc:
        ap.error(f'--spacecraft: {exc}')
    run_dir = Path(args.run_dir)
    if not (run_dir / 'summary.json').is_file():
        what = ('does not exist' if not run_dir.exists() else 'is not a directory'
                if not run_dir.is_dir() else 'has no summary.json')
        return cli.usage_error('scripts/report.sh', f'{run_dir} is not a run directory (it '
                               f'{what}); give the directory scripts/run.sh or replay.sh wrote')
    # the report, the figures and summary.json are written into the run directory: a
    # read-only one is said before anything is computed
    from gw_dynamics.framework.outdir import unwritable
    why = unwritable(run_dir, 'report')
    if why is not None:
        print(f'report: cannot write into {run_dir}: {why}; the report and the metrics go '
              'there (copy the run directory somewhere writable); nothing done', file=sys.stderr)
        return cli.EXIT_FAILED
    # SIGINT (whatever this process inherited: a background job's comes ignored) and
    # SIGTERM end it as Ctrl-C does, the workers with it
    from gw_dynamics.framework.process import interruptible
    interruptible()
    try:
        rep = make_report(run_dir, args.recompute, sc, quiet=args.quiet)
    except KeyboardInterrupt:
        print('report: interrupted; run it again to make the report', file=sys.stderr)
        return cli.EXIT_INTERRUPTED
    except ReportInputError as exc:
        return cli.usage_error('scripts/report.sh', str(exc))
    except BagMetadataError as exc:
        return cli.usage_error('scripts/report.sh', str(exc))
    except OSError as exc:                        # a full disk, a read-only run directory
        print(f'report: {exc}; summary.json is as it was', file=sys.stderr)
        return cli.EXIT_FAILED
    except TaskError as exc:                      # a worker's (its last line says what)
        last = (str(exc).strip().splitlines() or ['?'])[-1]
        print(f'report: a report task failed: {last}; summary.json is as it was',
              file=sys.stderr)
        return cli.EXIT_FAILED
    inp = json.loads((run_dir / 'summary.json').read_text())['report_input']
    print(f'report: {rep}')
    if not inp['complete'] or inp['readable_s'] < inp['run_sim_s'] - 1e-6:
        print(f'report: the bag is damaged or partial ({"; ".join(inp["problems"]) or "it ends early"}): '
              f'complete for {inp["readable_s"]:.1f} s of {inp["run_sim_s"]:.1f} s; metrics from '
              f'{inp["metrics_from"]} (exit status 3)', file=sys.stderr)
        return cli.EXIT_PARTIAL
    return cli.EXIT_OK


if __name__ == '__main__':
    sys.exit(main())
