"""Solving one loop: LTI helpers, the generalized plant, the gamma iteration and the
controller reduction (python-control + slycot hinfsyn). Rationale: :mod:`gw_dfacs.design.synthesis`."""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla


from gw_dfacs.design.spec import LoopSpec

GAMMA_OPT_RTOL = 1e-2
HSV_REL_TOL = 1e-7


# ------------------------------------------------------------------ LTI helpers
def _ct():
    import control as ct
    warnings.filterwarnings('ignore', category=FutureWarning, module='control')
    warnings.filterwarnings('ignore', category=DeprecationWarning, module='control')
    return ct


def shifted(sys, eps):
    """sys(s - eps): every pole moved right by eps."""
    ct = _ct()
    sys = ct.ss(sys)
    return ct.ss(sys.A + eps * np.eye(sys.nstates), sys.B, sys.C, sys.D)


def plant_w(J: float, T: float):
    """Exact ZOH double integrator 1/(J s^2) in the w-plane."""
    ct = _ct()
    s = ct.tf('s')
    return ct.ss((1 - s * T / 2) / (J * s ** 2))


def weights(sp: LoopSpec):
    ct = _ct()
    s = ct.tf('s')
    w1 = (s / sp.m1 + sp.w_b) / (s + sp.a1 * sp.w_b)
    w2 = ct.tf([1.0 / sp.k_max], [1.0])
    w3 = (s + sp.w_t / sp.m3) / (sp.a3 * s + sp.w_t)
    f = ct.tf([sp.w_r ** 2], [1.0, 2 * sp.zeta_r * sp.w_r, sp.w_r ** 2])
    return w1, w2, w3, f


def generalized_plant(sp: LoopSpec, T: float):
    """P(w~): inputs [w_r, w_d, u], outputs [z1, z2, z3, v], plant and F shifted by eps."""
    ct = _ct()
    w1, w2, w3, f = weights(sp)
    G = shifted(plant_w(sp.inertia, T), sp.eps)
    Fs = shifted(f, sp.eps)
    blocks = []
    for sys, i, o in ((G, 'tq', 'y'), (Fs, 'u', 'uf'), (ct.ss(w1), 'v', 'z1'),
                      (ct.ss(w2), 'u', 'z2'), (ct.ss(w3), 'y', 'z3'),
                      (ct.ss([], [], [], [[sp.w_d]]), 'wd', 'dd')):
        sys = ct.ss(sys.A, sys.B, sys.C, sys.D, inputs=[i], outputs=[o])
        blocks.append(sys)
    blocks.append(ct.summing_junction(inputs=['uf', 'dd'], output='tq'))
    blocks.append(ct.summing_junction(inputs=['wr', '-y'], output='v'))
    P = ct.interconnect(blocks, inplist=['wr', 'wd', 'u'], outlist=['z1', 'z2', 'z3', 'v'])
    return ct.ss(P.A, P.B, P.C, P.D)


def hinf_controller(P, gamma: float):
    """Central H-infinity controller at a given gamma (slycot SB10FD); u = K v."""
    import slycot
    ct = _ct()
    n, m, p = P.nstates, P.ninputs, P.noutputs
    ak, bk, ck, dk, rcond = slycot.sb10fd(n, m, p, 1, 1, gamma, P.A, P.B, P.C, P.D)
    return ct.ss(ak, bk, ck, dk), np.asarray(rcond)


def _admissible(P, gamma: float) -> bool:
    try:
        K, _ = hinf_controller(P, gamma)
    except Exception:  # noqa: BLE001 - slycot raises for gamma below the optimum
        return False
    return bool(np.max(np.real(P.lft(K, 1, 1).poles())) < 0)


def gamma_optimal(P, lo: float = 0.05, hi: float = 50.0, rtol: float = 1e-3) -> float:
    """Bisection (geometric) for the smallest admissible gamma, to rtol."""
    if not _admissible(P, hi):
        raise RuntimeError(f'no admissible H-infinity controller even at gamma = {hi}')
    while hi / lo > 1 + rtol:
        mid = math.sqrt(lo * hi)
        if _admissible(P, mid):
            hi = mid
        else:
            lo = mid
    return hi


def design_gamma(gamma_opt: float, backoff: float) -> float:
    return gamma_opt * backoff


def split_integrator(A, B, C, D, w_b: float):
    """Modal split of the controller's slowest real pole (the near-integrator): returns
    (a0, b0, c0, As, Bs, Cs, D) with the system = c0 b0 / (s - a0) + stable part."""
    ev = np.linalg.eigvals(A)
    i = int(np.argmin(np.abs(ev)))
    p0 = ev[i]
    if abs(p0.imag) > 0 or abs(p0) > 1e-2 * w_b:
        raise RuntimeError(f'controller has no near-integrator pole (slowest pole {p0})')
    others = np.delete(ev, i)
    if np.min(np.abs(others)) < 1e3 * abs(p0.real):
        raise RuntimeError('near-integrator pole not separated from the other poles')
    p0 = p0.real
    Ts, Z, sdim = sla.schur(A, output='real', sort=lambda x, y: abs(x - p0) <= 1e-9 * abs(p0) and y == 0)
    if sdim != 1:
        raise RuntimeError('could not isolate the near-integrator pole')
    a0, a12, A22 = Ts[0, 0], Ts[0:1, 1:], Ts[1:, 1:]
    X = sla.solve_sylvester(a0 * np.eye(1), -A22, -a12)      # a0 X - X A22 = -a12
    n = A.shape[0]
    Tb = np.eye(n)
    Tb[0:1, 1:] = X
    Ti = np.eye(n)
    Ti[0:1, 1:] = -X
    Bn = Ti @ Z.T @ B
    Cn = C @ Z @ Tb
    return a0, Bn[0, 0], Cn[0, 0], A22, Bn[1:], Cn[:, 1:], D


def minimal_balanced(As, Bs, Cs):
    """Balanced minimal realisation (square-root B&T, AB09AD) of a stable SISO part;
    drops states with Hankel SV < HSV_REL_TOL * largest; canonical signs (B > 0)."""
    import slycot
    n = As.shape[0]
    with warnings.catch_warnings():      # "order > minimal order": expected, that is the point
        warnings.simplefilter('ignore')
        _, _, _, _, hsv = slycot.ab09ad('C', 'B', 'N', n, 1, 1, As.copy(), Bs.copy(), Cs.copy(), nr=n)
    nr = int(np.sum(hsv > HSV_REL_TOL * hsv[0]))
    if nr < n and hsv[nr - 1] < 1e3 * hsv[nr]:
        raise RuntimeError(f'no clear gap in the Hankel singular values {hsv}')
    _, Ar, Br, Cr, _ = slycot.ab09ad('C', 'B', 'N', n, 1, 1, As.copy(), Bs.copy(), Cs.copy(), nr=nr)
    sgn = np.where(Br[:, 0] < 0, -1.0, 1.0)
    Ar = sgn[:, None] * Ar * sgn[None, :]
    return Ar, sgn[:, None] * Br, Cr * sgn[None, :], hsv


# ------------------------------------------------------------------ synthesis of one loop
@dataclass
class LoopResult:
    spec: LoopSpec
    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: float
    gamma: float
    gamma_opt: float
    rcond: list
    hsv: list
    near_integrator_pole: float
    n_full: int
    metrics: dict = field(default_factory=dict)
    failures: list = field(default_factory=list)


def synthesize_loop(sp: LoopSpec, T: float, gamma: float | None = None) -> LoopResult:
    ct = _ct()
    P = generalized_plant(sp, T)
    g_opt = gamma_optimal(P)
    g = design_gamma(g_opt, sp.gamma_backoff) if gamma is None else float(gamma)
    if g <= g_opt:
        raise RuntimeError(f'{sp.name}: gamma {g} is not above gamma_opt {g_opt:.4f}')
    Kt, rcond = hinf_controller(P, g)
    if np.min(rcond) < 1e-5:
        raise RuntimeError(f'{sp.name}: ill-conditioned synthesis, rcond = {rcond}')
    Ka = ct.ss(Kt.A - sp.eps * np.eye(Kt.nstates), Kt.B, Kt.C, Kt.D)      # K~(w + eps)
    _, _, _, f = weights(sp)
    Kw = ct.ss(f) * Ka                                                      # torque = F u
    a0, b0, c0, As, Bs, Cs, D = split_integrator(Kw.A, Kw.B, Kw.C, Kw.D, sp.w_b)
    Ar, Br, Cr, hsv = minimal_balanced(As, Bs, Cs)
    r = b0 * c0
    bi, ci = math.sqrt(abs(r)), math.copysign(math.sqrt(abs(r)), r)
    n = 1 + Ar.shape[0]
    Ac = np.zeros((n, n))
    Ac[1:, 1:] = Ar                                   # integrator exactly at the origin
    Bc = np.vstack([[[bi]], Br])
    Cc = np.hstack([[[ci]], Cr])
    Kz = ct.c2d(ct.ss(Ac, Bc, Cc, D), T, method='bilinear')
    A, B, C, Dd = (np.array(Kz.A), np.array(Kz.B).ravel(), np.array(Kz.C).ravel(),
                   float(np.asarray(Kz.D).ravel()[0]))
    if np.max(np.abs(A[0, 1:])) > 1e-14 or np.max(np.abs(A[1:, 0])) > 1e-14 or abs(A[0, 0] - 1) > 1e-14:
        raise RuntimeError(f'{sp.name}: Tustin map did not keep the integrator decoupled')
    A[0, :] = 0.0
    A[:, 0] = 0.0
    A[0, 0] = 1.0
    # DFACS convention: e = estimate - reference = -v  ->  u = -K v
    return LoopResult(sp, A, B, -C, -Dd, g, g_opt, rcond.tolist(), hsv.tolist(), float(a0),
                      Kw.nstates)
