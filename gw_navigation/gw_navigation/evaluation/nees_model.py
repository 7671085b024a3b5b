"""The 95 % band of a run's time-averaged attitude NEES from the filter's own error dynamics.

A run's NEES series is strongly autocorrelated (the attitude error of a filter that averages
its star tracker over the whole run wanders over hundreds of seconds), so its time average
has far fewer than n independent samples. Estimating that count from the run's own series
(:func:`gw_navigation.evaluation.analysis.effective_samples`) is biased high at the few to
few tens of samples a 4000 s run has, and the band built on it is too narrow
(:mod:`gw_navigation.evaluation.nees_coverage`). This module takes the count from the filter
instead, where the hypothesis under test puts it.

If the filter is consistent (its model, Q, R and initial covariance are the truth), its
error e_k is a zero-mean Gaussian process whose second moments the filter defines:
E[e_k e_k'] = P_k (its covariance after the update of step k) and, for l > k,
E[e_l e_k'] = Phi_{l<-k} P_k with Phi_{l<-k} = Phi_l ... Phi_{k+1}, Phi_j = (E - K_j H) F_j
the closed loop of prediction and update (the noise entering after step k is independent of
e_k). The NEES eps_k = e_k' A_k e_k, A_k the inverse of the attitude block of P_k, has mean 3
(dof), variance 6, and Cov(eps_k, eps_l) = 2 tr(A_k C_kl A_l C_kl'), C_kl the attitude block
of E[e_k e_l'] (Gaussian quadratic forms). Over a window W of n steps its average has

    Var = (1 / n^2) sum_{l in W} [6 + 4 tr(A_l M_l)],
    M_l = sum_{k < l, k in W} Phi_{l<-k} B_k Phi_{l<-k}',   B_k = P_k[:, att] A_k P_k[att, :],

M by the recursion M_l = Phi_l (M_{l-1} + [l-1 in W] B_{l-1}) Phi_l': one pass over the run,
nothing estimated from the data. Its third cumulant comes the same way, with a backward
recursion beside it (:func:`mean_nees_cumulants`), and the band is that of a shifted, scaled
chi-square of the same three cumulants (:func:`band_three_moments`; a two-moment chi-square
puts the lower end too low where the average has only a few effective samples: for the MEKF's
4000 s runs, 0.7 % of a consistent filter's runs fall below it instead of 2.5 %). Tested
against Monte Carlo runs of a consistent filter (:func:`simulate_mean_nees`: the variance, the
third cumulant, the share of runs inside the band) and against the sums written out.

:func:`filter_recursion` drives the on-board filter's own covariance arithmetic
(:meth:`gw_navigation.mekf.Mekf.step_matrices`, the sensors it fuses every step of science
mode) from its initial covariance; :func:`run_band` builds the filter of a run's spacecraft
as the run does (a kernel of that spacecraft, two steps) and returns the band of a window of
that run, for the metrics (:func:`gw_navigation.evaluation.analysis.nees_stats`). The
filter's matrices are those of its second step, held: in science mode they change by parts
in 1e6 over a run (the recursion reproduces a run's recorded attitude covariance; tested). It
assumes every sensor fused at every step with fixed noise: the metrics compare each run's
recorded attitude covariance with the model's (:func:`check_covariance`) and use the band only
where they agree (not after an outage, a rejection or a reset). Where the filter estimates the
star tracker's noise on board (``navigation.mekf.star_tracker_noise``), the variance each of
its updates used is the run's recorded ``star_tracker_sigma_rad`` (NavSolution), and the
model takes that sequence (:func:`star_tracker_variances`): the band is then the one of a
filter consistent with the noise it believed at each step.
"""
from __future__ import annotations

import copy
import json
import math
from pathlib import Path
from typing import Iterable, Iterator

import numpy as np

from gw_dynamics.models.plant.core import ALPHA

ATT = slice(12, 15)                     # dq_v in the MEKF's error state (mekf.I_QV)
# what the MEKF fuses every step of science mode (mekf.SENSOR_ROWS)
SENSORS = ('grs', 'star_tracker', 'mosa_angle')


def measurement_rows(name: str, sensors: tuple = SENSORS) -> slice:
    """The rows of sensor ``name`` in the stacked measurement of ``sensors`` (the order
    :meth:`gw_navigation.mekf.Mekf._rows` stacks them in)."""
    from gw_navigation.mekf import SENSOR_ROWS
    start = 0
    for s in sensors:
        n = len(SENSOR_ROWS[s])
        if s == name:
            return slice(start, start + n)
        start += n
    raise KeyError(f'{name} is not one of {sensors}')


def _advance(m, b_prev, phi, p, inside, att):
    """One step of the forward recursion: (M_k, B_k or None, A_k)."""
    if phi is not None and m is not None:
        m = phi @ (m if b_prev is None else m + b_prev) @ phi.T
    elif phi is not None and b_prev is not None:
        m = phi @ b_prev @ phi.T
    ainv = np.linalg.inv(p[att, att])
    b = None
    if inside:
        cols = p[:, att]
        b = cols @ ainv @ cols.T
    return m, b, ainv


def mean_nees_moments(steps: Iterable[tuple], att: slice = ATT, dof: int = 3) -> dict:
    """Mean and variance of the time-averaged NEES of a consistent filter over a window.

    ``steps``: per step k from the filter's start, ``(phi_k, p_k, in_window)``: the closed-loop
    error transition into step k (None at the first), the covariance after its update, and
    whether the step's NEES is averaged. Returns ``{'n_samples', 'variance', 'n_effective'}``
    (``n_effective`` = 2 dof / variance: the independent samples that would give that
    variance)."""
    m = b_prev = None
    total = 0.0
    n = 0
    for phi, p, inside in steps:
        m, b_prev, ainv = _advance(m, b_prev, phi, p, inside, att)
        if inside:
            total += 2.0 * dof
            if m is not None:
                total += 4.0 * float(np.sum(ainv * m[att, att].T))      # tr(A M_att)
            n += 1
    if n == 0:
        raise ValueError('mean_nees_moments: no step inside the window')
    var = total / (n * n)
    return {'n_samples': n, 'variance': var, 'n_effective': 2.0 * dof / var}


def mean_nees_cumulants(steps_from, n_steps: int, att: slice = ATT, dof: int = 3,
                        segment: int = 1000) -> dict:
    """The first three cumulants of the time-averaged NEES of a consistent filter (its
    variance as :func:`mean_nees_moments`, and its third cumulant, which sets the skew of its
    distribution and so where the lower end of a band lies).

    For Gaussian errors the cumulants of sum_k eps_k are kappa_2 = 2 sum_kl tr(A_k C_kl A_l
    C_lk) and kappa_3 = 8 sum_klm tr(A_k C_kl A_l C_lm A_m C_mk). Each trace of kappa_3 is the
    same for every order of (k, l, m), so kappa_3 = 8 (dof n + 6 S2 + 6 S3) with
    S2 = sum_{k<l} tr(A_l M_l) (the variance's) and S3 = sum_{k<l<m} = sum_l tr(M_l Abar_l P_l
    R_l), R_l = sum_{m>l in W} Phi_{m<-l}' Abar_m Phi_{m<-l} by the backward recursion
    R_{l-1} = Phi_l' (Abar_l [l in W] + R_l) Phi_l. The backward pass goes segment by segment
    from checkpoints of the forward one, recomputing each segment's steps.

    ``steps_from(k0, token)``: yields ``(phi_k, p_k, in_window, token_k)`` for k = k0 ..
    n_steps - 1, ``token`` what step k0 - 1 yielded as its token (None for k0 = 0): the state
    that restarts the recursion there. Returns ``{'n_samples', 'variance', 'third',
    'n_effective', 'skewness'}``."""
    ckpt = []
    m = b_prev = token = None
    k = -1
    s2 = 0.0
    n = 0
    for k, (phi, p, inside, tok) in enumerate(steps_from(0, None)):
        if k % segment == 0:
            ckpt.append((k, token, m, b_prev))
        m, b_prev, ainv = _advance(m, b_prev, phi, p, inside, att)
        if inside:
            n += 1
            if m is not None:
                s2 += float(np.sum(ainv * m[att, att].T))
        token = tok
    if k + 1 != n_steps:
        raise ValueError(f'mean_nees_cumulants: {k + 1} steps, not the {n_steps} said')
    if n == 0:
        raise ValueError('mean_nees_cumulants: no step inside the window')
    s3 = 0.0
    r = None
    for k0, tok0, m, b_prev in reversed(ckpt):
        seg = []
        for _, (phi, p, inside, _tok) in zip(range(k0, min(k0 + segment, n_steps)),
                                            steps_from(k0, tok0)):
            m, b_prev, ainv = _advance(m, b_prev, phi, p, inside, att)
            y = (m[:, att] @ ainv) @ p[att, :] if inside and m is not None else None
            seg.append((phi, ainv if inside else None, y))
        for phi, ainv, y in reversed(seg):
            if y is not None and r is not None:
                s3 += float(np.sum(y * r.T))                         # tr(Y_l R_l)
            if phi is None:
                break
            acc = np.zeros_like(phi) if r is None else r.copy()
            if ainv is not None:
                acc[att, att] += ainv
            r = phi.T @ acc @ phi
    k2 = 2.0 * (dof * n + 2.0 * s2)
    k3 = 8.0 * (dof * n + 6.0 * s2 + 6.0 * s3)
    var, third = k2 / n ** 2, k3 / n ** 3
    return {'n_samples': n, 'variance': var, 'third': third, 'n_effective': 2.0 * dof / var,
            'skewness': third / var ** 1.5}


def band_three_moments(mean: float, variance: float, third: float,
                       level: float = 0.95) -> tuple[float, float]:
    """The two-sided ``level`` band of a variable of these first three cumulants, fitted as a
    shifted, scaled chi-square a + b chi2(nu) (Pearson's three-moment fit, as Imhof and Liu,
    Tang and Zhang use for quadratic forms): nu = 8 var^3 / third^2, b = third / (4 var),
    a = mean - b nu."""
    from scipy import stats
    if not third > 0:
        raise ValueError('band_three_moments: the third cumulant must be positive')
    nu = 8.0 * variance ** 3 / third ** 2
    b = third / (4.0 * variance)
    a = mean - b * nu
    q = (1.0 - level) / 2.0
    return (float(a + b * stats.chi2.ppf(q, nu)), float(a + b * stats.chi2.ppf(1.0 - q, nu)))


def _kalman_step(fs, noise, h, r, rd, eye, p) -> tuple:
    """One prediction P -> fs P fs' + noise and Joseph-form update by ``h`` (variances ``r``,
    ``rd`` = diag(r)) of the covariance ``p``: (its covariance after, the gain K, E - K h)."""
    pm = fs @ p @ fs.T + noise
    pm = 0.5 * (pm + pm.T)
    kg = np.linalg.solve(h @ pm @ h.T + rd, h @ pm).T
    ikh = eye - kg @ h
    p = ikh @ pm @ ikh.T + (kg * r) @ kg.T
    return 0.5 * (p + p.T), kg, ikh


def kalman_steps(fs: np.ndarray, noise: np.ndarray, h: np.ndarray, r: np.ndarray,
                 p0: np.ndarray, n_steps: int, window_from: int, r_at=None):
    """``steps_from(k0, p_prev)`` for :func:`mean_nees_cumulants`: the steps k0 .. n_steps - 1
    of :func:`kalman_recursion`, restarted from the covariance of step k0 - 1 (``p_prev``;
    None: from the start), each with its covariance as the token. ``r_at``: k -> the
    measurement variances of step k's update (a noise the filter estimates as it goes;
    None: ``r`` at every step)."""
    eye = np.eye(np.shape(p0)[0])
    rd = np.diag(r)

    def steps_from(k0: int, p_prev):
        if k0 == 0:
            p = np.array(p0, dtype=float)
            yield None, p, window_from <= 0, p
            k0 = 1
        elif p_prev is None:
            raise ValueError(f'kalman_steps: a restart at step {k0} needs the covariance of '
                             'the step before')
        else:
            p = p_prev
        for k in range(k0, n_steps):
            if r_at is None:
                p, _, ikh = _kalman_step(fs, noise, h, r, rd, eye, p)
            else:
                rk = np.asarray(r_at(k), float)
                p, _, ikh = _kalman_step(fs, noise, h, rk, np.diag(rk), eye, p)
            yield ikh @ fs, p, k >= window_from, p
    return steps_from


def kalman_recursion(fs: np.ndarray, noise: np.ndarray, h: np.ndarray, r: np.ndarray,
                     p0: np.ndarray, n_steps: int, window_from: int,
                     r_at=None) -> Iterator[tuple]:
    """``(phi_k, p_k, in_window)`` of a Kalman filter for steps 0 .. n_steps - 1: step 0 its
    initial covariance ``p0``, every later step the prediction P -> fs P fs' + noise and the
    Joseph-form update by ``h`` with measurement variances ``r`` (mekf_jit.kalman_update's
    arithmetic); phi_k = (E - K_k h) fs; ``in_window``: k >= window_from; ``r_at``: as
    :func:`kalman_steps`."""
    for phi, p, inside, _ in kalman_steps(fs, noise, h, r, p0, n_steps, window_from,
                                          r_at)(0, None):
        yield phi, p, inside


def filter_matrices(f, sensors: tuple = SENSORS) -> tuple:
    """``(fs, noise, h, r, p0)`` of the MEKF ``f`` (after at least one prediction): its last
    step matrices (:meth:`gw_navigation.mekf.Mekf.step_matrices`), the rows and variances of
    ``sensors`` (the star tracker's the datasheet's, also where the filter has begun to
    estimate it: :func:`star_tracker_variances` gives a run's own) and its initial covariance
    (``initialise``'s, on a copy)."""
    mats = f.step_matrices()
    if mats is None:
        raise ValueError('filter_matrices: the filter has not predicted yet (no step matrices)')
    g = copy.deepcopy(f)
    g.initialise(g.q.copy(), g.x1[:12].copy(), float(g.x1[ALPHA]))
    g.use_datasheet_star_tracker_noise()       # not a first estimate of it
    h, r = g._rows(tuple(sensors))
    return mats[0], mats[1], np.array(h), np.array(r), g.P.copy()


def filter_recursion(f, n_steps: int, window_from: int,
                     sensors: tuple = SENSORS) -> Iterator[tuple]:
    """:func:`kalman_recursion` of the MEKF ``f`` (:func:`filter_matrices`): its own
    covariance arithmetic from its initial covariance, every step fused by ``sensors``."""
    return kalman_recursion(*filter_matrices(f, sensors), n_steps, window_from)


def simulate_mean_nees(fs, noise, h, r, p0, n_steps: int, window_from: int, runs: int,
                       rng: np.random.Generator, att: slice = ATT, r_true=None,
                       p0_true=None, r_at=None) -> np.ndarray:
    """The time-averaged NEES of ``runs`` independent runs of a filter: its true error starts
    as N(0, p0_true), the truth's process noise is ``noise`` and its measurement noise
    ``r_true`` (both default the filter's own: consistent by construction; ``r_true`` one
    row per run for runs of different truths), and the error
    moves by the filter's prediction and update (e = (E - K h)(fs e + w) - K v, the gains of
    :func:`kalman_recursion`), its NEES taken against the filter's covariance. ``r_at``: k ->
    the filter's variances of step k (:func:`kalman_steps`), and the truth's too unless
    ``r_true``. The Monte Carlo counterpart of :func:`mean_nees_moments` (tests;
    ``nees_coverage``)."""
    def root(c):
        # a square root L L' = c of a covariance whose states span tens of decades (metres of
        # test mass offset, radians, newtons): factored on its diagonal's scale, else the
        # small states' part is lost to the large ones' rounding
        c = 0.5 * (c + c.T)
        d = np.sqrt(np.clip(np.diag(c), 0.0, None))
        d[d == 0.0] = 1.0
        w, v = np.linalg.eigh(c / np.outer(d, d))
        return d[:, None] * (v * np.sqrt(np.clip(w, 0.0, None)))
    nq = root(noise)
    n = p0.shape[0]
    sq_r = np.sqrt(np.asarray(r if r_true is None else r_true, float))   # (m,) or (runs, m)
    e = rng.standard_normal((runs, n)) @ root(p0 if p0_true is None else p0_true).T
    acc = np.zeros(runs)
    count = 0
    p = np.array(p0, dtype=float)
    eye = np.eye(n)
    rd = np.diag(r)
    for k in range(n_steps):
        if k > 0:
            if r_at is None:
                p, kg, ikh = _kalman_step(fs, noise, h, r, rd, eye, p)
            else:
                rk = np.asarray(r_at(k), float)
                p, kg, ikh = _kalman_step(fs, noise, h, rk, np.diag(rk), eye, p)
                if r_true is None:
                    sq_r = np.sqrt(rk)
            em = e @ fs.T + rng.standard_normal((runs, n)) @ nq.T
            e = em @ ikh.T - (rng.standard_normal((runs, sq_r.shape[-1])) * sq_r) @ kg.T
        if k >= window_from:
            ea = e[:, att]
            acc += np.einsum('ij,ij->i', ea, np.linalg.solve(p[att, att], ea.T).T)
            count += 1
    return acc / count


def onboard_filter(files: list[Path], overrides: dict, spacecraft: str):
    """The navigation filter of ``spacecraft`` as the run builds it (a kernel of that
    spacecraft alone, two steps: initialised, then one prediction and update), and the
    step [s]."""
    _, f, dt = _onboard(files, overrides, spacecraft)
    return f, dt


def _onboard(files, overrides, spacecraft):
    """(the navigation estimator, its MEKF, the step [s]) of :func:`onboard_filter`."""
    from gw_dynamics.framework.constants import sc_index
    from gw_dynamics.runner.kernel import Kernel
    k = Kernel(files, dict(overrides), [spacecraft])
    k.run_loop(2)
    est = k.mods[sc_index(spacecraft)]['navigation'].est
    f = getattr(est, 'f', None)
    if f is None or not hasattr(f, 'step_matrices') or f.step_matrices() is None:
        raise ValueError(f'{spacecraft}: the navigation estimator {type(est).__name__} is not '
                         'an initialised MEKF (no model band for it)')
    return est, f, float(f.dt)


# the seed whose second step the band's filter matrices are taken at: the flight software's
# knowledge does not depend on the run seed (the seed draws the truth), and the filter's
# matrices at that point differ between seeds by parts in 1e10 (the linearisation point), so
# one seed serves a scenario and the band of a run is the same whichever run, worker or order
# computed it first; each run's own recorded covariance is checked against the model's
# (:func:`check_covariance`)
BAND_SEED = 1
_BANDS: dict[tuple, dict] = {}          # per process: (inputs, spacecraft, window) -> band
_MAX_BANDS = 16


def _hash(data: bytes) -> str:
    import hashlib
    return hashlib.sha256(data).hexdigest()


def _digest(files) -> tuple:
    return tuple(_hash(Path(f).read_bytes()) for f in files)


def star_tracker_variances(st_sigma_rad, n_steps: int) -> np.ndarray | None:
    """The star tracker variance (of dq_v, the filter's rows) each step's update used, from
    a run's recorded ``star_tracker_sigma_rad`` (NavSolution: the sigma the filter weighs its
    *next* sample with, so step k's update used step k - 1's), or None where the filter kept
    its datasheet's (the series constant, or not given). ValueError if the series cannot be
    the filter's: its length, a step without it (0: the filter not yet initialised there),
    a value not finite."""
    if st_sigma_rad is None:
        return None
    sig = np.asarray(st_sigma_rad, float)
    if len(sig) != n_steps:
        raise ValueError(f'the recorded star tracker sigma has {len(sig)} steps, the run '
                         f'{n_steps}')
    if n_steps < 2 or np.all(sig[:-1] == sig[0]):
        return None
    bad = ~(np.isfinite(sig[:-1]) & (sig[:-1] > 0))
    if bad.any():
        k = int(np.argmax(bad))
        raise ValueError(f'no star tracker sigma recorded at step {k} (the filter not '
                         'initialised there)' if sig[k] == 0 else
                         f'the recorded star tracker sigma is not finite at step {k}')
    var = np.full(n_steps, np.nan)
    var[1:] = (0.5 * sig[:-1]) ** 2
    return var


def run_band(files, overrides: dict | None, spacecraft: str, n_steps: int,
             settle_s: float, dt_s: float, st_sigma_rad=None) -> dict:
    """The 95 % band of a run's time-averaged attitude NEES (steps 0 .. n_steps - 1, those
    from ``settle_s`` on) from its filter's own error dynamics (:func:`mean_nees_cumulants`,
    :func:`band_three_moments`), for the metrics: ``{'n_effective', 'band_95', 'skewness',
    'n_samples', 'estimator', 'p_att_rad2'}`` (``estimator``: the code of the estimator the
    parameters build; ``p_att_rad2``: the model's attitude covariance of every step, (n, 3,
    3), for :func:`check_covariance`). Cached per process on the parameter files' contents,
    the overrides (the seed and the run's output settings left out), the spacecraft and the
    window. ``st_sigma_rad``: the run's recorded star tracker sigma per step; where the
    filter estimated that noise on board (``navigation.mekf.star_tracker_noise``) the model
    takes the variance each update used from it (:func:`star_tracker_variances`,
    ``star_tracker_noise``: 'recorded'), else the parameters' ('parameters'). ValueError when
    the estimator is no MEKF or the parameters do not build (the caller keeps the series' own
    estimate)."""
    ov = {k: v for k, v in (overrides or {}).items() if k not in ('sim.seed', 'run.dir',
                                                                    'run.record')}
    start = int(math.ceil(settle_s / dt_s - 1e-9))
    try:
        st_var = star_tracker_variances(st_sigma_rad, int(n_steps))
        key = (_digest(files), json.dumps(ov, sort_keys=True), spacecraft, int(n_steps), start,
               None if st_var is None else _hash(st_var.tobytes()))
        hit = _BANDS.get(key)
        if hit is None:
            hit = _compute_band([Path(f) for f in files], ov, spacecraft, int(n_steps), start,
                                st_var)
            while len(_BANDS) >= _MAX_BANDS:
                _BANDS.pop(next(iter(_BANDS)))
            _BANDS[key] = hit
    except ValueError as exc:
        raise ValueError(f'{spacecraft}: no model NEES band ({exc})') from None
    except Exception as exc:       # the band is auxiliary: any failure is said, not raised
        raise ValueError(f'{spacecraft}: no model NEES band ({type(exc).__name__}: {exc})') \
            from None
    return dict(hit, band_95=list(hit['band_95']))


def _with_star_tracker(r: np.ndarray, st_var: np.ndarray):
    """k -> the variances ``r`` with the star tracker's rows those of step k (``st_var``)."""
    rows = measurement_rows('star_tracker')

    def r_at(k):
        rk = r.copy()
        rk[rows] = st_var[k]
        return rk
    return r_at


def _compute_band(files: list[Path], ov: dict, spacecraft: str, n_steps: int,
                  start: int, st_var: np.ndarray | None = None) -> dict:
    ov = dict(ov, **{'sim.seed': BAND_SEED, 'run.dir': '', 'run.record': False})
    est, f, dt = _onboard(files, ov, spacecraft)
    fs, noise, h, r, p0 = filter_matrices(f)
    base = kalman_steps(fs, noise, h, r, p0, n_steps, start,
                        None if st_var is None else _with_star_tracker(r, st_var))
    p_att = np.empty((n_steps, 3, 3))

    def steps_from(k0, tok):
        for i, item in enumerate(base(k0, tok)):
            if k0 == 0:
                p_att[i] = 4.0 * item[1][ATT, ATT]       # dq_v -> angle, as recorded
            yield item
    c = mean_nees_cumulants(steps_from, n_steps)
    lo, hi = band_three_moments(3.0, c['variance'], c['third'])
    # rounded: the band must not depend on the last bits of a process's arithmetic
    return {'n_effective': round(c['n_effective'], 3), 'band_95': (round(lo, 5), round(hi, 5)),
            'skewness': round(c['skewness'], 4), 'n_samples': c['n_samples'],
            'estimator': int(est.code),
            'star_tracker_noise': 'parameters' if st_var is None else 'recorded',
            'p_att_rad2': p_att}


def check_covariance(recorded: np.ndarray, model: np.ndarray, tol: float = 1e-3) -> str | None:
    """None if a run's recorded attitude covariance (n, 3, 3) is the model's at every step
    (relative to each step's largest element, within ``tol``: the held matrices reproduce a
    science-mode run to ~1e-5), else why not: a sensor outage or rejection, an attitude
    reset or other parameters change the filter's error dynamics, and the band is not this
    run's."""
    n = min(len(recorded), len(model))
    if len(recorded) != len(model):
        return f'the run has {len(recorded)} steps, the model {len(model)}'
    rec = np.asarray(recorded[:n], float)
    mod = np.asarray(model[:n], float)
    scale = np.abs(mod).reshape(n, -1).max(axis=1)
    dev = np.abs(rec - mod).reshape(n, -1).max(axis=1) / np.where(scale > 0, scale, 1.0)
    bad = ~(dev <= tol)                                   # NaN counts as off
    if bad.any():
        k = int(np.argmax(bad))
        return (f'its recorded attitude covariance departs from the model\'s from step {k} on '
                f'(by {float(dev[k]):.1e}; at most {float(np.nanmax(dev)):.1e}): the filter did '
                'not fuse every sensor at every step with fixed noise (an outage, a rejection, '
                'a reset), so the band is not this run\'s')
    return None
