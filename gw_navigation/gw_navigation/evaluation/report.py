"""Report of a run, from its bag and summary (no middleware): the paper's Figs 9-11 and Table 2,
the estimator comparison, the point-ahead angles seen during the run and the acquisition
timeline, written as PNG figures and ``report.md`` into ``RUN/report/``.

    python -m gw_navigation.evaluation.report RUN_DIR [--recompute] [--spacecraft a]

``scripts/report.sh`` wraps this; ``scripts/run.sh`` calls it at the end of a run (unless
``--no-report``). ``--recompute`` recomputes the metrics from the bag (baselines replayed
offline, companion loops re-run) and rewrites them into ``summary.json``.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from gw_dynamics.bag.shards import bag_health
from gw_dynamics.framework.constants import spacecraft_list

from gw_navigation.evaluation import analysis as A

STATE_COLOURS = {
    'IDLE': '#dddddd', 'PRE_POINTING': '#9ecae1', 'SCANNING': '#fdae6b', 'STARING': '#c7e9c0',
    'CCD_ALIGN': '#74c476', 'ROUGH': '#fd8d3c', 'FINE': '#6baed6', 'TRACKING': '#31a354',
    'FAILED': '#de2d26',
}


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


def fig_attitude(s: A.Series, sc: str, path: Path) -> None:
    """Fig. 9: measured, true and estimated attitude angles (relative to the desired attitude,
    so that the slow turn of the constellation does not hide the micro-radians) with an
    enlarged view."""
    plt = _plt()
    true = A.rotvec_errors(s.q_ref, s.q_true)
    meas = A.rotvec_errors(s.q_ref, s.q_meas)
    est = A.rotvec_errors(s.q_ref, s.q_est)
    z = _zoom_window(s.t_s, 30.0)
    fig, ax = plt.subplots(3, 2, figsize=(11, 7.5), sharex='col',
                           gridspec_kw={'width_ratios': [2.2, 1]})
    for i, name in enumerate(('theta (x)', 'phi (y)', 'psi (z)')):
        for col, m in ((0, np.ones_like(z)), (1, z)):
            a = ax[i, col]
            ok = m & s.st_valid
            a.plot(s.t_s[ok], meas[ok, i] * 1e6, '.', ms=1.0 if col == 0 else 2.5, color='0.6',
                   label='measured (star tracker)')
            a.plot(s.t_s[m], true[m, i] * 1e6, '-', lw=0.9, color='C0', label='true')
            e = m & s.est_valid
            a.plot(s.t_s[e], est[e, i] * 1e6, '-', lw=0.9, color='C1', label='estimated')
            a.grid(alpha=0.3)
        ax[i, 0].set_ylabel(f'{name} [urad]')
    ax[0, 0].legend(loc='upper right', fontsize=8, markerscale=6)
    _finish_with_zoom(plt, fig, ax, f'SC {sc.upper()}: attitude relative to the desired attitude', path)


def fig_errors(s: A.Series, sc: str, path: Path) -> None:
    """Fig. 10: measurement and estimation errors per axis, with an enlarged view."""
    plt = _plt()
    em = A.rotvec_errors(s.q_true, s.q_meas)
    ee = A.rotvec_errors(s.q_true, s.q_est)
    z = _zoom_window(s.t_s, 60.0)
    fig, ax = plt.subplots(3, 2, figsize=(11, 7.5), sharex='col',
                           gridspec_kw={'width_ratios': [2.2, 1]})
    for i, name in enumerate('xyz'):
        for col, m in ((0, np.ones_like(z)), (1, z)):
            a = ax[i, col]
            ok = m & s.st_valid
            a.plot(s.t_s[ok], em[ok, i] * 1e6, '-', lw=0.4, color='0.6', label='measurement error')
            e = m & s.est_valid
            a.plot(s.t_s[e], ee[e, i] * 1e6, '-', lw=0.9, color='C3', label='estimation error (MEKF)')
            a.grid(alpha=0.3)
        ax[i, 0].set_ylabel(f'{name} [urad]')
    ax[0, 0].legend(loc='upper right', fontsize=8)
    _finish_with_zoom(plt, fig, ax, f'SC {sc.upper()}: attitude measurement and estimation errors', path)


def _finish_with_zoom(plt, fig, ax, title: str, path: Path) -> None:
    """Titles, time labels and the file of a 3 x 2 figure (whole run | enlarged view)."""
    ax[0, 0].set_title(title)
    ax[0, 1].set_title('enlarged view')
    ax[2, 0].set_xlabel('t [s]')
    ax[2, 1].set_xlabel('t [s]')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# line styles of the estimator comparison: a baseline that coincides with the running
# estimator (the small-angle filter near its linearisation attitude) dashed over it
EST_STYLE = {'mekf': dict(color='k', lw=1.8), 'small_angle': dict(color='C2', lw=1.1, ls='--'),
             'st_kf': dict(color='C1', lw=1.0), 'star_tracker': dict(color='C3', lw=0.8)}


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


def fig_estimators(s: A.Series, reps: dict, sc: str, settle_s: float, path: Path) -> None:
    """Estimation error of every estimator (the running one and the baselines replayed on the
    same recorded inputs): amplitude spectral density per axis, down to 1/3300 s (the slowest
    part is where the estimators differ), each labelled with its mean |error|."""
    plt = _plt()
    fs = 1.0 / (s.t_s[1] - s.t_s[0]) if len(s.t_s) > 1 else 10.0
    mask = s.t_s >= settle_s
    running = A.ESTIMATOR_NAMES.get(s.estimator, 'running')
    series = {f'{running} (in the loop)': (s.q_est, s.est_valid)}
    order = ('star_tracker', 'st_kf', 'mekf', 'small_angle')          # the dashed one on top
    series.update({k: reps[k] for k in sorted(reps, key=lambda x: order.index(x) if x in order else 9)
                   if k != running})
    fig, ax = plt.subplots(1, 3, figsize=(13, 4.2), sharey=True)
    for name, (q, ok) in series.items():
        n = min(len(q), len(s.q_true))
        m = mask[:n] & ok[:n]
        if m.sum() < 64:
            continue
        e = A.rotvec_errors(s.q_true[:n][m], q[:n][m])
        f, asd = log_binned_asd(e, fs)
        style = EST_STYLE.get(name.split(' ')[0], dict(lw=0.9))
        for i in range(3):
            ax[i].loglog(f, asd[:, i], label=f'{name}: ē_e {np.abs(e[:, i]).mean():.2e} rad',
                         **style)
    for i, a in enumerate(ax):
        a.set_title(f'SC {sc.upper()} estimation error, {"xyz"[i]}')
        a.set_xlabel('f [Hz]')
        a.grid(alpha=0.3, which='both')
    ax[0].set_ylabel('ASD [rad/sqrt(Hz)]')
    for a in ax:
        a.legend(fontsize=7, loc='lower left')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fig_control(s: A.Series, loop: dict | None, sc: str, settle_s: float, path: Path) -> None:
    """Fig. 11: the control error (true pointing error) of the estimate-fed loop and of the
    measurement-fed loop: (a) time domain, (b) amplitude spectral density."""
    plt = _plt()
    ctrl = A.rotvec_errors(s.q_ref, s.q_true)
    fs = 1.0 / (s.t_s[1] - s.t_s[0]) if len(s.t_s) > 1 else 10.0
    mask = s.t_s >= settle_s
    other = None
    if loop is not None and f'{sc}_control_error_rad' in loop:
        other = (loop['t_s'], loop[f'{sc}_control_error_rad'])
    fig, ax = plt.subplots(2, 3, figsize=(13, 6.5))
    for i in range(3):
        a = ax[0, i]
        if other is not None:
            a.plot(other[0], other[1][:, i] * 1e6, lw=0.5, color='0.55', label='measurement-fed')
        a.plot(s.t_s, ctrl[:, i] * 1e6, lw=0.7, color='C2', label='estimate-fed (MEKF)')
        a.set_title(f'(a) SC {sc.upper()} control error, {"xyz"[i]}')
        a.set_xlabel('t [s]')
        a.grid(alpha=0.3)
        b = ax[1, i]
        if other is not None:
            mo = other[0] >= settle_s
            if mo.sum() > 64:
                f, asd = A.psd(other[1][mo], fs)
                b.loglog(f[1:], asd[1:, i], lw=0.8, color='0.55', label='measurement-fed')
        if mask.sum() > 64:
            f, asd = A.psd(ctrl[mask], fs)
            b.loglog(f[1:], asd[1:, i], lw=0.8, color='C2', label='estimate-fed (MEKF)')
        b.set_title(f'(b) amplitude spectral density, {"xyz"[i]}')
        b.set_xlabel('f [Hz]')
        b.grid(alpha=0.3, which='both')
    ax[0, 0].set_ylabel('urad')
    ax[1, 0].set_ylabel('rad/sqrt(Hz)')
    ax[0, 0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fig_paa_run(bag: Path, spacecraft: list[str], step_s: float, path: Path) -> bool:
    """Point-ahead angles of the six benches during the run (from the navigation solutions)."""
    plt = _plt()
    d = A.load_topics(bag, [f'/sc_{sc}/navigation/solution' for sc in spacecraft])
    if not any(d.values()):
        return False
    fig, ax = plt.subplots(1, 2, figsize=(12, 4))
    for sc in spacecraft:
        nv = d.get(f'/sc_{sc}/navigation/solution', [])[::10]
        if not nv:
            continue
        t = np.array([int(r['step']) for r in nv]) * step_s
        inp = np.array([r['paa_inplane_rad'] for r in nv])
        out = np.array([r['paa_outplane_rad'] for r in nv])
        for b in range(2):
            ax[0].plot(t, inp[:, b] * 1e6, label=f'{sc.upper()}{b + 1}')
            ax[1].plot(t, out[:, b] * 1e6, label=f'{sc.upper()}{b + 1}')
    ax[0].set_title('in-plane PAA (eq 10) during the run')
    ax[1].set_title('out-of-plane PAA (eq 11) during the run')
    for a in ax:
        a.set_xlabel('t [s]')
        a.set_ylabel('urad')
        a.grid(alpha=0.3)
    ax[0].legend(fontsize=8, ncol=3)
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


def _fmt(x, p=3):
    return '—' if x is None or (isinstance(x, float) and not np.isfinite(x)) else f'{x:.{p}e}'


def _pct(x):
    return '—' if x is None or not np.isfinite(x) else f'{100 * x:.2f} %'


def table2(metrics: dict) -> list[str]:
    lines = ['| SC | estimator | quantity | x | y | z |', '|---|---|---|---|---|---|']
    for sc, m in metrics.get('spacecraft', {}).items():
        name = m.get('estimator_name', 'mekf')
        lines.append(f'| {sc.upper()} | star tracker | ē_m [rad] | ' +
                     ' | '.join(_fmt(v) for v in m['e_m_rad']) + ' |')
        lines.append(f'| {sc.upper()} | **{name}** (in the loop) | ē_e [rad] | ' +
                     ' | '.join(_fmt(v) for v in m['e_e_rad']) + ' |')
        lines.append(f'| {sc.upper()} | **{name}** (in the loop) | ERR | ' +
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


def control_table(metrics: dict) -> list[str]:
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
            lines.append(row(sc, f'estimate-fed ({m.get("estimator_name", "")})', c,
                             m.get('mosa2_control_error', {})))
        for est, lp in loops.items():
            lc = lp['spacecraft'].get(sc, {})
            if lc.get('control_error'):
                label = 'measurement-fed' if est == 'star_tracker' else 'companion'
                lines.append(row(sc, f'{label} ({est})', lc['control_error'],
                                 lc.get('mosa2_control_error', {})))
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


def make_report(run_dir: Path, recompute: bool = False, spacecraft: list[str] | None = None) -> Path:
    run_dir = Path(run_dir)
    summary_path = run_dir / 'summary.json'
    try:
        summary = json.loads(summary_path.read_text())
    except (OSError, ValueError) as exc:
        raise SystemExit(f'report: cannot read {summary_path}: {exc}')
    bag = run_dir / 'bag'
    if not (bag / 'metadata.yaml').is_file():
        raise SystemExit(f'report: no bag in {bag} (metadata.yaml missing; scripts/bag_recover.sh '
                         'rebuilds it from the shards)')
    step_s = summary['step_ns'] / 1e9
    # what the report is computed from: a damaged bag is said in the report, in summary.json
    # (report_input) and in the exit status of scripts/report.sh
    per_step = [f'/sc_{sc}/{t}' for sc in summary.get('spacecraft', [])
                for t in ('plant/truth', 'sensors/frame', 'navigation/solution', 'dfacs/cmd')]
    health = bag_health(bag, int(summary['step_ns']), per_step)
    run_s = float(summary.get('sim_s') or 0.0)
    partial = health['readable_s'] < run_s - step_s / 2
    source = 'summary.json (computed when the run ended)'
    recomputed_error = ''
    if recompute or not summary.get('metrics') or 'error' in summary.get('metrics', {}):
        old = summary.get('metrics')
        if old and 'error' not in old and not health['complete'] and \
                'metrics_at_run_end' not in summary:
            summary['metrics_at_run_end'] = old      # of the complete data: kept, not lost
        try:
            summary['metrics'] = A.run_metrics(run_dir, summary)
            source = 'the bag, recomputed now'
        except Exception as exc:  # noqa: BLE001 - a damaged bag: said, not a traceback
            if health['complete']:
                raise
            recomputed_error = f'{type(exc).__name__}: {exc}'
            summary['metrics'] = {'error': f'not computable from the damaged bag: '
                                           f'{recomputed_error}'}
        if 'links' in summary['metrics']:
            summary['links'] = summary['metrics'].pop('links')
    summary['report_input'] = dict(health, metrics_from=source, run_sim_s=run_s)
    summary_path.write_text(json.dumps(summary, indent=1) + '\n')
    metrics = summary['metrics']
    out = run_dir / 'report'
    out.mkdir(exist_ok=True)
    settle = float(metrics.get('settle_s', 0.0))
    c_settle = float(metrics.get('control_settle_s', settle))
    scs = spacecraft or list(metrics.get('spacecraft', {}))
    md = [f'# gw-pointing run report: {summary.get("scenario")} (seed {summary.get("seed")})', '',
          f'- simulated {summary.get("sim_s")} s in {summary.get("wall_s")} s wall '
          f'(real-time factor {summary.get("real_time_factor")}x), layout {summary.get("layout")}, '
          f'status **{summary.get("status")}**',
          f'- estimator statistics after {settle:g} s, control statistics after {c_settle:g} s']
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
        md += ['## Estimator performance (paper Table 2, eq 44)', ''] + table2(metrics) + ['']
        md += ['Paper (Table 2): ē_m 4.99/5.02/5.01e-6 rad, ē_e 8.96/9.57/9.17e-7 rad, '
               'ERR 82.04/80.94/81.70 %.', '']
        md += ['### Filter consistency (attitude NEES, 3 dof)', '',
               '| SC | mean NEES | 95 % band | N_eff | within |', '|---|---|---|---|---|']
        for sc, m in metrics['spacecraft'].items():
            n = m.get('nees_attitude') or {}
            if n:
                md.append(f'| {sc.upper()} | {n["mean"]:.2f} | {n["band_95"][0]:.2f}–{n["band_95"][1]:.2f} '
                          f'| {n["n_effective"]} | {n["within_band"]} |')
        md += ['', '## Control error (paper Fig. 11)', ''] + control_table(metrics) + ['']
    loops = {}
    for est in metrics.get('loops', {}):
        f = run_dir / f'loop_{est}.npz'
        if f.is_file():
            loops[est] = dict(np.load(f))
    for sc in scs:
        s = A.spacecraft_series(bag, sc, step_s)
        if s is None:
            continue
        figs = []
        fig_attitude(s, sc, out / f'fig9_attitude_{sc}.png')
        fig_errors(s, sc, out / f'fig10_errors_{sc}.png')
        fig_control(s, loops.get('star_tracker'), sc, c_settle, out / f'fig11_control_{sc}.png')
        figs += [f'fig9_attitude_{sc}.png', f'fig10_errors_{sc}.png', f'fig11_control_{sc}.png']
        ef = run_dir / f'estimators_{sc}.npz'
        if ef.is_file():
            z = np.load(ef)
            reps = {k[:-2]: (z[k], z[k[:-2] + '_valid']) for k in z.files if k.endswith('_q')}
            fig_estimators(s, reps, sc, settle, out / f'estimators_{sc}.png')
            figs.append(f'estimators_{sc}.png')
        md += [f'## Spacecraft {sc.upper()}', ''] + [f'![{f}]({f})' for f in figs] + ['']
    if fig_paa_run(bag, summary.get('spacecraft', []), step_s, out / 'paa_run.png'):
        md += ['## Point-ahead angles during the run', '', '![paa_run](paa_run.png)', '']
    links = summary.get('links')
    if links:
        fig_acquisition(links, out / 'acquisition_timeline.png')
        md += ['## Laser link acquisition', ''] + links_table(links) + \
              ['', '![acquisition timeline](acquisition_timeline.png)', '']
    rep = out / 'report.md'
    rep.write_text('\n'.join(md) + '\n')
    return rep


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog='scripts/report.sh', description=__doc__.split('\n\n')[0])
    ap.add_argument('run_dir', type=Path, help='a run directory (holding bag/ and summary.json)')
    ap.add_argument('--recompute', action='store_true',
                    help='recompute the metrics from the bag and rewrite summary.json')
    ap.add_argument('--spacecraft', default=None, help='subset for the per-SC figures, e.g. a')
    args = ap.parse_args(sys.argv[1:] if argv is None else argv)
    try:
        sc = spacecraft_list(args.spacecraft) if args.spacecraft else None
    except ValueError as exc:
        ap.error(f'--spacecraft: {exc}')
    rep = make_report(args.run_dir, args.recompute, sc)
    inp = json.loads((Path(args.run_dir) / 'summary.json').read_text())['report_input']
    print(f'report: {rep}')
    if not inp['complete'] or inp['readable_s'] < inp['run_sim_s'] - 1e-6:
        print(f'report: the bag is damaged or partial ({"; ".join(inp["problems"]) or "it ends early"}): '
              f'complete for {inp["readable_s"]:.1f} s of {inp["run_sim_s"]:.1f} s; metrics from '
              f'{inp["metrics_from"]} (exit status 3)', file=sys.stderr)
        return 3
    return 0


if __name__ == '__main__':
    sys.exit(main())
