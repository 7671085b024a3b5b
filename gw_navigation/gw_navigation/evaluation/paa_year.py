"""``python -m gw_navigation.evaluation.paa_year``: point-ahead angles of the six benches over a year.

Reproduces the reference paper's Fig. 5 (section 3.2): the PAA (eq 9) and its in-plane and
out-of-plane components (eqs 10-11) of benches A1 .. C2 computed from the perturbed orbits
(Sun + eight planets as configured in ``orbits.yaml``), with the conventions of
:mod:`gw_navigation.paa` (spacecraft rest frame by default; signs about z_b of eq 12).

Outputs in ``--out DIR``:

* ``paa.csv``: ``t_s,bench,remote,paa_rad,paa_inplane_rad,paa_outplane_rad,light_time_s,arm_m``,
  one row per bench per sample (samples at ``k * step`` for ``0 <= k * step <= span``, both
  ends included; rows ordered by time, then A1, A2, B1, B2, C1, C2). ``light_time_s`` is the
  incident beam's light time dt_lr, ``arm_m`` the instantaneous distance |r_remote(t) - r(t)|;
* ``paa.png``: in-plane and out-of-plane PAA of the six benches (µrad) over the span;
* ``paa_stats.json`` / ``paa_stats.md``: per-bench mean, min, max and peak-to-peak of the
  total, in-plane and out-of-plane PAA, the checks at the two ends of each link, the same
  summary in the other frame (heliocentric / rest frame), the first-order predictions and
  the comparison with the paper.

Exit status: 0 success, 2 bad usage or configuration.
"""
from __future__ import annotations

import time

_T_START = time.perf_counter()

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from gw_dynamics.framework import cli  # noqa: E402
from gw_dynamics.framework.params import ConfigError, load_node_params  # noqa: E402
from gw_dynamics.models.orbits import core as orb  # noqa: E402

from gw_navigation import paa as PAA  # noqa: E402

CSV_COLUMNS = ('t_s', 'bench', 'remote', 'paa_rad', 'paa_inplane_rad', 'paa_outplane_rad',
               'light_time_s', 'arm_m')
YEAR_DAYS = 365.25
NODE_FQN = '/link_delay'       # the universe's orbits (the truth), as the link delay flies them
#: Light-time margin of the ephemeris on either side of the span, s.
MARGIN_S = 60.0
MAX_SAMPLES = 5_000_000

#: The reference paper's numbers (section 3.2, text on Fig. 5).
PAPER = {
    'inplane_mean_rad': -1.985e-6,
    'inplane_pp_rad': 4.0e-8,
    'outplane_mean_rad': 0.0,
    'outplane_pp_rad': 6.90e-6,
    'outplane_pp_alt_rad': 3.98e-4,     # the first of the two p-p values the text quotes
    'statement': 'the two in-plane PAAs at opposite ends of one link have equal magnitude '
                 'and opposite sign',
}

EPILOG = """\
Output (DIR): paa.csv, paa.png, paa_stats.json, paa_stats.md (see the module docstring of
gw_navigation.evaluation.paa_year). Parameters: the installed package config files
(gw_dynamics.runner.spec.config_files()), then each --params-file in order (later files win),
as the link delay (the universe's orbits) sees them; only orbit.* (and, where the files'
dispersions draw the truth's orbit-determination offsets orbit.od_*, the run seed: --seed) is
used. An existing, non-empty DIR is never overwritten (exit 2).
"""


def parse(argv: list[str]) -> argparse.Namespace:
    ap = cli.parser('paa_year', 'Point-ahead angles (reference paper eqs 9-11, Fig. 5) of the '
                    'six optical benches over a span of the perturbed orbits: CSV, figure and '
                    'statistics.', EPILOG, quiet_help='print no summary table (errors are '
                    'still printed)')
    ap.add_argument('--out', type=Path, required=True, metavar='DIR', help='output directory')
    ap.add_argument('--days', type=float, default=YEAR_DAYS, metavar='D',
                    help=f'span in days from the epoch (default {YEAR_DAYS}: one year)')
    ap.add_argument('--step-s', type=float, default=3600.0, metavar='S',
                    help='sample spacing in seconds (default 3600)')
    ap.add_argument('--params-file', action='append', default=[], type=Path, metavar='FILE',
                    help='extra params file(s), loaded after the package config files (may repeat)')
    ap.add_argument('--frame', choices=PAA.FRAMES, default='sc',
                    help='sc: spacecraft rest frame, with aberration (default, what the PAAM '
                    'corrects); inertial: heliocentric directions')
    ap.add_argument('--seed', type=int, default=None, metavar='N',
                    help='run seed of the truth orbit\'s orbit-determination offsets, where the '
                    'params files\' dispersions draw them (orbit.od_*, e.g. the acquisition '
                    'scenario\'s); default: the files\' sim.seed')
    ap.add_argument('--no-cache', action='store_true',
                    help='compute the ephemeris without reading or writing the orbit cache')
    return ap.parse_args(argv)


# ----------------------------------------------------------------------------- inputs
def param_files(extra: list[Path]) -> list[Path]:
    from gw_dynamics.runner.spec import config_files
    files = list(config_files()) + [Path(p).resolve() for p in extra]
    for f in files:
        if not Path(f).is_file():
            raise ConfigError(f'params file {f} does not exist')
    return files


def sample_times(span_s: float, step_s: float) -> np.ndarray:
    """``k * step_s`` for ``0 <= k * step_s <= span_s`` (both ends when they fall on the grid)."""
    if not (math.isfinite(span_s) and span_s > 0.0):
        raise ConfigError(f'--days must be positive, got {span_s / 86400.0!r}')
    if not (math.isfinite(step_s) and step_s > 0.0):
        raise ConfigError(f'--step-s must be positive, got {step_s!r}')
    n = int(math.floor(span_s / step_s * (1.0 + 1e-12))) + 1
    if n > MAX_SAMPLES:
        raise ConfigError(f'{n} samples requested (limit {MAX_SAMPLES}); use a larger --step-s')
    return step_s * np.arange(n, dtype=float)


# ----------------------------------------------------------------------------- statistics
def _summary(x: np.ndarray) -> dict:
    return {'mean': float(np.mean(x)), 'min': float(np.min(x)), 'max': float(np.max(x)),
            'pp': float(np.ptp(x))}


def bench_stats(res: PAA.ConstellationPaa) -> dict:
    out = {}
    for row, name in enumerate(res.names):
        out[name] = {
            'remote': res.remotes[row],
            'paa_rad': _summary(res.paa_rad[row]),
            'paa_inplane_rad': _summary(res.inplane_rad[row]),
            'paa_outplane_rad': _summary(res.outplane_rad[row]),
            'paa_inplane_outward_rad': _summary(
                PAA.inplane_outward(res.benches[row][1], res.inplane_rad[row])),
            'light_time_s': _summary(res.light_time_lr_s[row]),
            'arm_m': _summary(res.arm_m[row]),
        }
    return out


def link_stats(res: PAA.ConstellationPaa) -> list[dict]:
    """Same-time comparison of the two ends of each link."""
    out = []
    for link, ra, rb in res.link_ends():
        ia, ib = res.inplane_rad[ra], res.inplane_rad[rb]
        oa, ob = res.outplane_rad[ra], res.outplane_rad[rb]
        out.append({
            'link': link, 'ends': [res.names[ra], res.names[rb]],
            'inplane_max_abs_diff_rad': float(np.max(np.abs(ia - ib))),
            'inplane_max_abs_sum_rad': float(np.max(np.abs(ia + ib))),
            'inplane_max_abs_magnitude_diff_rad': float(np.max(np.abs(np.abs(ia) - np.abs(ib)))),
            'inplane_outward_max_abs_sum_rad': float(np.max(np.abs(
                PAA.inplane_outward(res.benches[ra][1], ia) + PAA.inplane_outward(res.benches[rb][1], ib)))),
            'outplane_max_abs_sum_rad': float(np.max(np.abs(oa + ob))),
            'outplane_max_abs_diff_rad': float(np.max(np.abs(oa - ob))),
            'inplane_same_sign_fraction': float(np.mean(np.sign(ia) == np.sign(ib))),
        })
    return out


def predictions(config: orb.OrbitConfig) -> dict:
    """First-order values of the rest-frame PAA for the rigid equal-arm design: relative
    vectors rotate at Omega = 2 pi / yr about z_ecl - n (|z_ecl - n| = 1 for 60 deg), i.e. at
    Omega / 2 about the normal and sqrt(3)/2 Omega in the plane, so n_ls - n_lr = 2 u / c
    with |u_in| = Omega L / 2, |u_out| <= sqrt(3)/2 Omega L."""
    omega = math.sqrt(orb.GM_SUN_M3PS2 / orb.SEMI_MAJOR_AXIS_M ** 3)
    oml = omega * config.arm_m / orb.C_MPS
    return {'omega_radps': omega, 'inplane_abs_rad': oml, 'outplane_pp_rad': 2.0 * math.sqrt(3.0) * oml,
            'inertial_inplane_pp_rad': 4.0 * math.sqrt(orb.GM_SUN_M3PS2 / orb.SEMI_MAJOR_AXIS_M) / orb.C_MPS}


def frame_digest(res: PAA.ConstellationPaa) -> dict:
    """Compact per-bench summary (for the frame not written to the CSV)."""
    return {name: {'paa_max_rad': float(res.paa_rad[r].max()),
                   'inplane_mean_rad': float(res.inplane_rad[r].mean()),
                   'inplane_pp_rad': float(np.ptp(res.inplane_rad[r])),
                   'outplane_mean_rad': float(res.outplane_rad[r].mean()),
                   'outplane_pp_rad': float(np.ptp(res.outplane_rad[r]))}
            for r, name in enumerate(res.names)}


def build_stats(res: PAA.ConstellationPaa, other: PAA.ConstellationPaa, config: orb.OrbitConfig,
                files: list[Path], step_s: float, span_s: float) -> dict:
    y, m, d, fd = _jd2cal(config.epoch_tdb_jd)
    return {
        'frame': res.frame,
        'epoch_tdb': f'{y:04d}-{m:02d}-{d:02d} +{fd * 24:.3f} h TDB (JD {config.epoch_tdb_jd})',
        'orbit_config': config.to_dict(),
        'params_files': [str(f) for f in files],
        'span_s': span_s, 'step_s': step_s, 'n_samples': int(res.t_s.size),
        'columns': list(CSV_COLUMNS),
        'conventions': {
            'inplane': 'signed about e_z = n_lr(bench 2) x n_lr(bench 1) normalised (z_b of eq 12), '
                       'positive = counter-clockwise about z_b (= +z_T, geometry.paam_rotation in-plane)',
            'outplane': 'signed by n_ls . e_z, positive = towards +z_b (= +z_T)',
            'inplane_outward': '+inplane for bench 1, -inplane for bench 2 (positive away from '
                               'the other bench axis); stats only',
            'frame': ('spacecraft rest frame (exact aberration of both directions by the '
                      'heliocentric velocity of the bench)' if res.frame == 'sc'
                      else 'heliocentric inertial directions (no aberration)'),
        },
        'benches': bench_stats(res),
        'links': link_stats(res),
        'other_frame': {'frame': other.frame, 'benches': frame_digest(other),
                        'links': link_stats(other)},
        'prediction_first_order': predictions(config),
        'paper': PAPER,
    }


def _jd2cal(jd: float):
    import erfa
    y, m, d, fd = erfa.jd2cal(jd, 0.0)
    return int(y), int(m), int(d), float(fd)


# ----------------------------------------------------------------------------- outputs
def write_csv(path: Path, res: PAA.ConstellationPaa) -> None:
    names, remotes = res.names, res.remotes
    fmt = '%.3f,%s,%s,%.10e,%.10e,%.10e,%.12f,%.3f\n'
    lines = [','.join(CSV_COLUMNS) + '\n']
    cols = np.stack([res.paa_rad, res.inplane_rad, res.outplane_rad, res.light_time_lr_s,
                     res.arm_m], axis=-1)            # (6, n, 5)
    t = res.t_s.tolist()
    per_bench = [cols[r].tolist() for r in range(6)]
    for k, tk in enumerate(t):
        for r in range(6):
            a = per_bench[r][k]
            lines.append(fmt % (tk, names[r], remotes[r], a[0], a[1], a[2], a[3], a[4]))
    path.write_text(''.join(lines))


def plot(path: Path, res: PAA.ConstellationPaa, stats: dict) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    days = res.t_s / orb.DAY_S
    # One colour per bench; bench 1 wide and pale, bench 2 dashed on top: the two ends of a
    # link coincide in panel (a) and both stay visible.
    colours = {'A1': 'tab:blue', 'A2': 'tab:red', 'B1': 'tab:orange', 'B2': 'tab:purple',
               'C1': 'tab:green', 'C2': 'tab:brown'}
    fig, axes = plt.subplots(2, 1, figsize=(11, 7.5), sharex=True, layout='constrained')
    frame_txt = 'spacecraft rest frame' if res.frame == 'sc' else 'heliocentric frame'
    for ax, arr, what in ((axes[0], res.inplane_rad, 'In-plane'),
                          (axes[1], res.outplane_rad, 'Out-of-plane')):
        for r, name in enumerate(res.names):
            one = name[1] == '1'
            ax.plot(days, arr[r] * 1e6, color=colours[name], ls='-' if one else (0, (4, 3)),
                    lw=3.0 if one else 1.3, alpha=0.55 if one else 1.0, zorder=2 if one else 3,
                    label=f'{name} (-> {res.remotes[r]})')
        ax.set_ylabel(f'{what} PAA [\u00b5rad]')
        ax.grid(True, alpha=0.3)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc='outside right center', fontsize=9, title='bench')
    axes[0].set_title('(a) In-plane PAA, signed about $z_b$ (eq 12); link ends A1=B2, B1=C2, '
                      'C1=A2 coincide', fontsize=10)
    axes[1].set_title('(b) Out-of-plane PAA, signed towards $+z_b$; link ends equal and '
                      'opposite', fontsize=10)
    axes[1].set_xlabel(f'Time since epoch [days] (epoch {stats["epoch_tdb"].split(" (")[0]})')
    fig.suptitle(f'Point-ahead angles of the six optical benches ({frame_txt}, '
                 f'Sun + {"8 planets" if stats["orbit_config"]["planets"] else "no planets"}, '
                 f'{res.t_s.size} samples every {stats["step_s"]:g} s)', fontsize=11)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _u(x: float) -> str:
    return f'{x * 1e6:+.4f}'


def _n(x: float) -> str:
    return f'{x * 1e9:.2f}'


def write_md(path: Path, st: dict) -> None:
    b = st['benches']
    pred = st['prediction_first_order']
    other = st['other_frame']
    L = []
    L.append('# Point-ahead angles of the six benches\n')
    L.append(f'Frame: **{st["conventions"]["frame"]}**. Epoch {st["epoch_tdb"]}; span '
             f'{st["span_s"] / 86400:g} d, {st["n_samples"]} samples every {st["step_s"]:g} s; '
             f'orbits with planets = {st["orbit_config"]["planets"]}, L = {st["orbit_config"]["arm_m"]:g} m.\n')
    L.append('Conventions: in-plane ' + st['conventions']['inplane'] + '; out-of-plane ' +
             st['conventions']['outplane'] + '.\n')
    L.append('## Per bench (µrad; p-p also in nrad)\n')
    L.append('| bench | remote | PAA mean | PAA min | PAA max | PAA p-p | in-plane mean | in-plane min | '
             'in-plane max | in-plane p-p [nrad] | out-of-plane mean | out-of-plane min | '
             'out-of-plane max | out-of-plane p-p | light time [s] | arm [m] |')
    L.append('|' + '---|' * 16)
    for name, s in b.items():
        a, i, o = s['paa_rad'], s['paa_inplane_rad'], s['paa_outplane_rad']
        L.append(f'| {name} | {s["remote"]} | {_u(a["mean"])} | {_u(a["min"])} | {_u(a["max"])} | '
                 f'{a["pp"] * 1e6:.4f} | {_u(i["mean"])} | {_u(i["min"])} | {_u(i["max"])} | '
                 f'{_n(i["pp"])} | {_u(o["mean"])} | {_u(o["min"])} | {_u(o["max"])} | '
                 f'{o["pp"] * 1e6:.4f} | {s["light_time_s"]["min"]:.5f} .. {s["light_time_s"]["max"]:.5f} | '
                 f'{s["arm_m"]["min"]:.6e} .. {s["arm_m"]["max"]:.6e} |')
    L.append('\n## The two ends of each link (same times)\n')
    L.append('| link | ends | max abs(ip1 - ip2) | max abs(ip1 + ip2) | max abs(abs(ip1) - abs(ip2)) | '
             'outward convention: max abs(sum) | max abs(op1 + op2) | max abs(op1 - op2) |')
    L.append('|' + '---|' * 8)
    for k in st['links']:
        L.append(f'| {k["link"]} | {k["ends"][0]}, {k["ends"][1]} | {k["inplane_max_abs_diff_rad"]:.3e} | '
                 f'{k["inplane_max_abs_sum_rad"]:.3e} | {k["inplane_max_abs_magnitude_diff_rad"]:.3e} | '
                 f'{k["inplane_outward_max_abs_sum_rad"]:.3e} | {k["outplane_max_abs_sum_rad"]:.3e} | '
                 f'{k["outplane_max_abs_diff_rad"]:.3e} |')
    L.append('(rad)\n')
    L.append(f'## The other frame ({other["frame"]})\n')
    L.append('| bench | PAA max | in-plane mean | in-plane p-p | out-of-plane mean | out-of-plane p-p |')
    L.append('|' + '---|' * 6)
    for name, s in other['benches'].items():
        L.append(f'| {name} | {_u(s["paa_max_rad"])} | {_u(s["inplane_mean_rad"])} | '
                 f'{s["inplane_pp_rad"] * 1e6:.4f} | {_u(s["outplane_mean_rad"])} | '
                 f'{s["outplane_pp_rad"] * 1e6:.4f} |')
    L.append('(µrad)\n')
    ol = other['links']
    L.append(f'Link ends in that frame: max abs(ip1 + ip2) = '
             f'{max(k["inplane_max_abs_sum_rad"] for k in ol):.3e} rad, max abs(ip1 - ip2) = '
             f'{max(k["inplane_max_abs_diff_rad"] for k in ol):.3e} rad, max abs(op1 + op2) = '
             f'{max(k["outplane_max_abs_sum_rad"] for k in ol):.3e} rad.\n')
    L.append('## Comparison with the reference paper (sec. 3.2, Fig. 5)\n')
    sc = st if st['frame'] == 'sc' else None
    rest = (b if sc else None)
    if rest is None:      # the CSV frame is the heliocentric one: take the rest frame from 'other'
        ip_means = [s['inplane_mean_rad'] for s in other['benches'].values()]
        ip_pps = [s['inplane_pp_rad'] for s in other['benches'].values()]
        op_means = [s['outplane_mean_rad'] for s in other['benches'].values()]
        op_pps = [s['outplane_pp_rad'] for s in other['benches'].values()]
        hel = {n: {'inplane_pp_rad': s['paa_inplane_rad']['pp']} for n, s in b.items()}
    else:
        ip_means = [s['paa_inplane_rad']['mean'] for s in b.values()]
        ip_pps = [s['paa_inplane_rad']['pp'] for s in b.values()]
        op_means = [s['paa_outplane_rad']['mean'] for s in b.values()]
        op_pps = [s['paa_outplane_rad']['pp'] for s in b.values()]
        hel = other['benches']
    hel_pp = [s['inplane_pp_rad'] for s in hel.values()]
    links = st['links'] if sc else ol
    p = st['paper']
    if st['span_s'] < 365.0 * 86400.0:
        L.append(f'*The span ({st["span_s"] / 86400:g} d) is shorter than the paper\'s year: the '
                 'means and peak-to-peak values below are not comparable with it.*\n')
    L.append('| quantity | paper | this run (rest frame), six benches | first-order prediction |')
    L.append('|---|---|---|---|')
    L.append(f'| in-plane mean | {p["inplane_mean_rad"] * 1e6:+.3f} µrad | {min(ip_means) * 1e6:+.4f} .. '
             f'{max(ip_means) * 1e6:+.4f} µrad | +-{pred["inplane_abs_rad"] * 1e6:.4f} µrad (Omega L / c) |')
    L.append(f'| in-plane p-p | {p["inplane_pp_rad"] * 1e9:.0f} nrad | {min(ip_pps) * 1e9:.1f} .. '
             f'{max(ip_pps) * 1e9:.1f} nrad | 0 (rigid triangle) |')
    L.append(f'| out-of-plane mean | 0 | {min(op_means) * 1e6:+.4f} .. {max(op_means) * 1e6:+.4f} µrad | 0 |')
    L.append(f'| out-of-plane p-p | {p["outplane_pp_rad"] * 1e6:.2f} µrad | {min(op_pps) * 1e6:.4f} .. '
             f'{max(op_pps) * 1e6:.4f} µrad | {pred["outplane_pp_rad"] * 1e6:.4f} µrad (2 sqrt(3) Omega L / c) |')
    L.append(f'| "3.98e-4 rad" p-p | {p["outplane_pp_alt_rad"]:.3g} rad | heliocentric-frame in-plane p-p '
             f'{min(hel_pp):.4g} .. {max(hel_pp):.4g} rad | {pred["inertial_inplane_pp_rad"]:.4g} rad (4 v / c) |')
    L.append(f'| link ends, in-plane | equal magnitude, opposite sign | equal, same sign about z_b: max abs(ip1 - ip2) '
             f'= {max(k["inplane_max_abs_diff_rad"] for k in links):.2e} rad; outward convention: '
             f'max abs(sum) = {max(k["inplane_outward_max_abs_sum_rad"] for k in links):.2e} rad | |')
    L.append(f'| link ends, out-of-plane | (not stated) | equal and opposite: max abs(op1 + op2) = '
             f'{max(k["outplane_max_abs_sum_rad"] for k in links):.2e} rad | |')
    L.append('')
    L.append(EXPLANATION.format(
        ip=min(abs(x) for x in ip_means) * 1e6, ip_hi=max(abs(x) for x in ip_means) * 1e6,
        oml=pred['inplane_abs_rad'] * 1e6,
        dev=(1.0 - 1.985e-6 / pred['inplane_abs_rad']) * 100.0,
        opp=pred['outplane_pp_rad'] * 1e6, hel=max(hel_pp),
        arm_lo=min(s['arm_m']['min'] for s in b.values()),
        arm_hi=max(s['arm_m']['max'] for s in b.values())))
    if 'wall_s' in st:
        L.append(f'Wall time of the run: {st["wall_s"]:.2f} s ('
                 + ', '.join(f'{k} {v:.2f} s' for k, v in st.get('timings_s', {}).items()) + ').')
    path.write_text('\n'.join(L) + '\n')


EXPLANATION = """\
### Explanation of the differences

* **Frame / PAA definition.** The paper's magnitudes are those of the PAA in the spacecraft's
  rest frame, set by the *relative* velocity of the two ends: n_ls - n_lr = 2 (v_j - v_i)_perp / c.
  Read literally in the heliocentric frame, eq 9 gives 2 v_j,perp / c with the remote's full
  orbital velocity (~30 km/s): up to ~200 µrad, in-plane, swinging by {hel:.3e} rad p-p over the
  year. That is the "3.98e-4 rad" the paper quotes next to 6.90e-6 rad (its out-of-plane
  sentence), apparently a heliocentric-frame value left in the text. The aberration of both
  directions by the bench's own velocity removes it at first order in v/c (it does not cancel in
  the PAA, it is ~100 times the PAA); second-order terms are below 2e-12 rad
  (gw_navigation.paa docstring).
* **Magnitudes.** In the rest frame the in-plane PAA is the rotation of the triangle about its
  normal (Omega / 2 in inertial space) times 2 L / c, i.e. Omega L / c = {oml:.4f} µrad; we get
  {ip:.4f} .. {ip_hi:.4f} µrad (Sun-only orbits give Omega L / c on all six benches; the planets
  shift the means by less than 0.1 %; the arms here span {arm_lo:.5e} .. {arm_hi:.5e} m). The
  paper's 1.985 µrad is {dev:.2f} % below Omega L / c, more than our orbits vary: it points to a
  slightly different constellation (e.g. a mean arm of ~2.99e9 m, another orbit design or
  epoch); the paper does not give its initial conditions. The in-plane p-p
  (tens of nrad, from the flexing and the eccentric motion) and the out-of-plane p-p
  (2 sqrt(3) Omega L / c = {opp:.4f} µrad, the in-plane part of the rotation) agree with the paper.
* **Sign of the in-plane PAA.** Here it is signed about z_b = e_z = V_S2 x V_S1 (eq 12), which is
  -n for this triangle (A -> B -> C counter-clockwise about n) on all three spacecraft, and all six
  in-plane PAAs are positive. The paper's bench numbering runs the other way round the triangle
  (its B MOSA1 points at A; here B1 points at C), which flips z_b of eq 12, and with it the
  in-plane sign, to the paper's negative value. The sign follows the orientation of the normal
  (numbering, sense of rotation of the triangle), not the physics.
* **"Equal magnitude, opposite sign at the two ends of a link".** The magnitudes agree to
  ~1e-13 rad. With both benches' in-plane angle measured about the same normal z_b (as the MOSA
  frames of gw_dynamics.models.geometry do, z_T = z_b on both benches) the two ends have the *same*
  sign: in a rigidly rotating triangle each end sees the other move the same way round. The
  statement holds in the mirrored per-bench convention (positive away from the other bench's
  axis; the two ends of a link are always a bench 1 and a bench 2), see the "outward" column,
  and approximately (to the rest-frame PAA, ~1 %) for the heliocentric-frame values. The
  out-of-plane PAAs, on the other hand, are equal and opposite at the two ends in the common
  convention.
"""


def print_summary(st: dict, timings: dict, out: Path) -> None:
    print(f'PAA of the six benches ({"rest frame" if st["frame"] == "sc" else "heliocentric frame"}), {st["n_samples"]} samples '
          f'every {st["step_s"]:g} s over {st["span_s"] / 86400:g} d, epoch {st["epoch_tdb"]}')
    print(f'{"bench":>5} {"->":>2} {"PAA min..max [µrad]":>22} {"in-plane mean [µrad]":>21} '
          f'{"p-p [nrad]":>10} {"out-of-plane mean [µrad]":>25} {"p-p [µrad]":>10} {"light time [s]":>18}')
    for name, s in st['benches'].items():
        a, i, o, lt = s['paa_rad'], s['paa_inplane_rad'], s['paa_outplane_rad'], s['light_time_s']
        print(f'{name:>5} {s["remote"]:>2} {a["min"] * 1e6:10.4f}..{a["max"] * 1e6:<10.4f} '
              f'{i["mean"] * 1e6:+21.5f} {i["pp"] * 1e9:10.2f} {o["mean"] * 1e6:+25.5f} '
              f'{o["pp"] * 1e6:10.4f} {lt["min"]:8.5f}..{lt["max"]:<8.5f}')
    for k in st['links']:
        print(f'link {k["link"]} ({k["ends"][0]}, {k["ends"][1]}): in-plane max|ip1-ip2| = '
              f'{k["inplane_max_abs_diff_rad"]:.2e}, max|ip1+ip2| = {k["inplane_max_abs_sum_rad"]:.2e}; '
              f'out-of-plane max|op1+op2| = {k["outplane_max_abs_sum_rad"]:.2e} rad')
    oth = st['other_frame']
    pp = [s['inplane_pp_rad'] for s in oth['benches'].values()]
    print(f'{oth["frame"]} frame: in-plane p-p {min(pp):.4e} .. {max(pp):.4e} rad; paper: '
          f'in-plane {PAPER["inplane_mean_rad"]:+.3e} rad (p-p {PAPER["inplane_pp_rad"]:.1e}), '
          f'out-of-plane p-p {PAPER["outplane_pp_rad"]:.2e} (and {PAPER["outplane_pp_alt_rad"]:.2e}) rad')
    print('timings: ' + ', '.join(f'{k} {v:.2f} s' for k, v in timings.items()))
    print(f'wrote {out}/paa.csv, paa.png, paa_stats.json, paa_stats.md; wall time {st["wall_s"]:.2f} s')


# ----------------------------------------------------------------------------- main
def run(args: argparse.Namespace) -> dict:
    timings = {}
    wall_a = time.perf_counter()
    timings['imports'] = wall_a - _T_START
    files = param_files(args.params_file)
    if args.seed is not None and args.seed < 0:
        raise ConfigError(f'--seed must be >= 0, got {args.seed}')
    overrides = {} if args.seed is None else {'sim.seed': int(args.seed)}
    config = orb.OrbitConfig.from_params(load_node_params(files, NODE_FQN, overrides))
    span_s = float(args.days) * orb.DAY_S
    t_s = sample_times(span_s, float(args.step_s))
    t0, t1 = -MARGIN_S, float(t_s[-1]) + MARGIN_S
    wall_b = time.perf_counter()
    eph = (orb.Ephemeris.compute(config, t0, t1) if args.no_cache
           else orb.Ephemeris.load_or_compute(config, t0, t1))
    wall_c = time.perf_counter()
    timings['ephemeris' + (' (cache)' if eph.from_cache else '')] = wall_c - wall_b
    res = PAA.constellation_paa(eph, t_s, args.frame)
    other = PAA.constellation_paa(eph, t_s, 'inertial' if args.frame == 'sc' else 'sc')
    wall_d = time.perf_counter()
    timings['paa (both frames)'] = wall_d - wall_c
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    st = build_stats(res, other, config, files, float(args.step_s), span_s)
    write_csv(out / 'paa.csv', res)
    wall_e = time.perf_counter()
    timings['csv'] = wall_e - wall_d
    plot(out / 'paa.png', res, st)
    wall_f = time.perf_counter()
    timings['figure'] = wall_f - wall_e
    st['timings_s'] = timings
    st['wall_s'] = time.perf_counter() - _T_START
    write_md(out / 'paa_stats.md', st)
    (out / 'paa_stats.json').write_text(json.dumps(st, indent=2) + '\n')
    st['wall_s'] = time.perf_counter() - _T_START
    if not getattr(args, 'quiet', False):
        print_summary(st, timings, out)
    return st


def main(argv: list[str] | None = None) -> int:
    args = parse(sys.argv[1:] if argv is None else argv)
    if args.out.exists() and (not args.out.is_dir() or any(args.out.iterdir())):
        print(f'paa_year: error: {args.out} exists and is not an empty directory (nothing is '
              'overwritten: name a new one)', file=sys.stderr)
        return 2
    try:
        run(args)
    except (ConfigError, orb.EphemerisRangeError) as exc:
        print(f'paa_year: error: {exc}', file=sys.stderr)
        return 2
    return 0


if __name__ == '__main__':
    sys.exit(main())
