"""Offline mixed-sensitivity H-infinity design of the SC attitude and MOSA2 pointing loops.

    python -m gw_dfacs.design.synthesis [--out FILE] [--check] [--quiet]
    scripts/synthesize_hinf.sh [same options]

writes ``gw_dfacs/config/controller.yaml`` (the discrete controllers evaluated at run time by
:mod:`gw_dfacs.hinf`) and prints the verification report. The reference paper (section 3.4)
designs its controller "using the mixed-sensitivity approach of H-infinity robust control
theory"; this module is that design for the plants and actuators of this emulation. It exits
non-zero when the synthesis fails or the design misses a requirement (below); with
``--check`` it re-runs the synthesis and compares it with the committed file instead of
writing it.

Plants (the on-board database ``onboard.spacecraft.*``, the knowledge the controllers are
designed and flown with, read through :func:`gw_dynamics.runner.spec.config_files` as DFACS
reads it; never the truth)
    SC attitude, per body axis: G(s) = 1 / (J s^2), J = ``onboard.spacecraft.inertia_diag_kgm2``
    (450 kg m^2, Table 1; one design for the three axes, verified on each axis' inertia).
    MOSA2 angle: G(s) = 1 / (J_p s^2) with J_p the MOSA2 inertia about its pivot,
    ``inertia_diag_kgm2[2] + mass * |com_from_pivot|^2`` = 0.8 + 20 * 0.3^2 = 2.6 kg m^2.
    Input torque [N m], output angle [rad]; the 0.1 s step is ``sim.step_ns``.
    The MOSA2 drive reacts on the platform (and the platform's rotation disturbs MOSA2);
    that coupling (inertia ratio 0.6 %) is left out of the design and checked afterwards.

Discrete design, exactly (w-plane)
    DFACS is a sampled loop: the command of step k is held over [t_k, t_k+1) (ZOH). The
    exact ZOH plant G(z) = T^2 (z + 1) / (2 J (z - 1)^2) is written in the w-plane,
    z = (1 + wT/2) / (1 - wT/2):  G_w(w) = (1 - wT/2) / (J w^2)  -- a double integrator with
    the ZOH's right-half-plane zero at 2/T. The continuous H-infinity problem is solved in w
    and the controller mapped back with the same bilinear (Tustin, no prewarp) map, which
    takes the imaginary axis onto the unit circle: nothing is approximated by the
    discretisation, and the discrete loop has the margins of the w-plane loop.

Poles on the imaginary axis (pole shift)
    The H-infinity Riccati solvers (slycot SB10AD behind python-control's ``mixsyn`` /
    ``hinfsyn``, and SB10FD used here) need a generalized plant without imaginary-axis
    poles (python-control's mixsyn refuses the bare double integrator), and the
    double integrator has two at the origin. The plant (and the roll-off filter) is designed
    in the shifted variable w~ = w + eps, i.e. for G~(w~) = G(w~ - eps), whose poles sit at
    +eps in the open right half plane -- an unstable plant, which H-infinity handles. The
    controller K~(w~) is mapped back as K(w) = K~(w + eps) (A_K - eps I): the true loop is
    then exactly the shifted loop evaluated on the line Re(w~) = eps, so every closed-loop
    pole has Re(w) < -eps (guaranteed stable, not just "close to" the shifted design; the
    small changes made afterwards -- integrator, minimal realisation -- are verified on the
    final discrete loop).
    eps = 1e-3 w_B, three decades below every weight corner: the weights and the loop shape
    are unaffected, the Riccati equations stay well conditioned (rcond ~ 1e-4).

Integral action
    Weights must be stable, so W1's "integrator" is a pole at -A1 w_B; the controller
    inherits it as a real pole near the origin (at -(A1 w_B + eps): 3.9e-5 rad/s attitude,
    1.1e-4 rad/s MOSA2). That pole is moved exactly to the origin (modal split, then z = 1
    after Tustin), which changes K only three decades below the crossover where
    |L| > 1e5, and gives exactly zero
    steady-state error to a constant disturbance torque and (double-integrator plant + one
    integrator = type 3 loop) to a reference turning at a constant rate. The plain S/KS/T
    problem makes that integral action very slow for an integrating plant (the closed loop
    keeps a pole near the integrator: ~7000 s decay of a torque-step error); it is made
    effective by a second exogenous input, a torque disturbance Wd * w_d at the plant input
    (the usual remedy for integrating plants, cf. Skogestad & Postlethwaite, Multivariable
    Feedback Control: S/KS designs respond poorly to input disturbances), which puts
    W1 S G Wd, W2 K S G Wd, W3 S G Wd into the H-infinity objective.

Generalized plant (augw's structure plus the disturbance input; built with
python-control ``interconnect``, solved with slycot SB10FD at a chosen gamma because
python-control's ``hinfsyn`` only offers the optimal, ill-conditioned SB10AD solution)::

    y  = G (F u + Wd w_d)          F: roll-off filter absorbed into the design plant
    v  = w_r - y                   measured error (reference / noise channel w_r)
    z1 = W1 v,  z2 = W2 u,  z3 = W3 y;   controller u = K~ v, torque = F u

Weights (w_B etc. per loop below; the reasoning is repeated in controller.yaml)
    W1(s) = (s / M1 + w_B) / (s + A1 w_B) -- performance: |S| <= gamma / |W1|. Errors below
        w_B are attenuated (slope +20 dB/dec down to A1 = 1e-4, i.e. 80 dB, effectively an
        integrator, made exact as above); M1 = 2 caps |S| at 6 dB (modulus margin 0.5 ->
        upper gain margin >= 6 dB, lower <= -3.5 dB, phase margin >= 29 deg at gamma = 1;
        achieved: |S| peak 4.5 dB).
    W2 = e_ref / u_ref (constant, on the pre-filter command u) -- control effort: an error of
        e_ref may cost at most u_ref of torque (|K S| <= gamma u_ref / e_ref). Attitude:
        e_ref = 1e-5 rad (the initial attitude errors, plant.yaml) for u_ref = 1e-5 N m (the
        thrusters' attitude authority around the 50 uN bias). MOSA2: the drive reacts on the
        platform, so the MOSA2 angle-sensor noise (1e-7 rad/rtHz) times |K S| must stay well
        below the thruster torque noise (1e-7 N m/rtHz): u_ref / e_ref = 0.1 N m/rad.
        The roll-off filter F(s) = w_r^2 / (s^2 + 2 zeta_r w_r s + w_r^2), w_r = 5 w_B,
        zeta_r = 0.7, is absorbed into the plant, so the weight on the actual torque is
        W2 / F: it rises at 40 dB/dec above w_r and forces the controller to roll off (an
        improper weight written as a proper one). The star-tracker/estimator noise above
        ~0.1 Hz then does not reach the actuators.
    W3(s) = (s + w_T / M3) / (A3 s + w_T), w_T = 4 w_B -- robustness and noise: |T| <= 2 at
        low frequency (robust stability against +-50 % actuator-gain / inertia errors),
        rolling off above w_T (two octaves above the S bandwidth) to <= 0.1 (sensor noise
        rejected by >= 20 dB, robustness to unmodelled dynamics up to 10x the model).
    Wd = d_ref / e_ref -- the torque disturbance relative to the error scale. Attitude:
        d_ref = 2e-7 N m (the solar radiation pressure torque), 0.02 N m/rad. MOSA2:
        d_ref = 1e-8 N m (drive/harness torques and the platform's control torques seen
        through the inertia ratio), 1e-3 N m/rad.
    w_B: attitude 0.035 rad/s, giving a closed-loop (T, -3 dB) bandwidth of ~0.01 Hz
        (crossover 4.5 mHz) while a 1e-5 rad error step costs 0.74e-5 N m (25 % margin on
        the 1e-5 N m budget): well below 0.1 Hz (the estimator noise is not fed to the
        thrusters: |K S| at 0.1 Hz is 35x below its peak), fast enough for the SRP torque
        (rejected with integral action, within 1 % in ~20 min) and the slowly turning
        reference (zero steady-state error). With J = 450 kg m^2 bandwidth and effort are
        tied (u ~ J w_c^2 e): 0.05 Hz would need ~25x the torque for the same error, so the
        design sits at the low end of 0.01-0.05 Hz. The thruster torque noise (1.4-1.8e-7
        N m/rtHz per axis for this layout) leaves ~1e-7 rad rms of attitude error, the size
        of the estimator error; a stiffer loop buys little (Wd x 5: 7e-8 rad, PM 34 deg).
        MOSA2 0.1 rad/s (closed-loop bandwidth ~0.035 Hz): with J_p = 2.6 kg m^2 the
        effort bound 0.1 N m/rad allows ~3x the attitude bandwidth. This is also about the
        noise optimum: the angle error from the drive torque noise (1.6e-8 rad rms, falls
        with bandwidth) and from the angle-sensor noise passed through T (2.2e-8 rad rms,
        grows with it) are balanced.
    gamma: the central suboptimal controller at gamma = 1.1 gamma_opt (gamma_opt by
        bisection to 1e-3) is used rather than the optimal one, which is ill-conditioned (a
        pole near -1e6). gamma_opt is ~1.7 (attitude) / ~1.45 (MOSA2), i.e. > 1: the weights
        are set at the physical scales (bandwidth w_B, effort e_ref/u_ref, SRP torque d_ref)
        and jointly ask for somewhat more than a double integrator allows -- the W1 S, W2 K S
        and W1 S G Wd blocks all sit near gamma (the H-infinity optimum equalises them).
        gamma is the factor by which that combined wish is missed; the requirements that
        matter are checked directly on the final loop (below) and are met.

Post-processing
    K(w) = F(w) K~(w + eps) (8 states) -> integrator moved to 0 and split off -> minimal
    balanced realisation of the stable part (slycot AB09AD, square-root balanced
    truncation; states with Hankel singular value < 1e-7 of the largest are exact pole-zero
    cancellations, e.g. W3's pole, and are dropped: 5 states in the end) -> Tustin at T
    (control.c2d 'bilinear') -> sign flipped to the DFACS error convention (estimate minus
    reference). The realisation is canonical (integrator first with |b| = |c|, balanced
    stable part with positive B), so the matrices are reproducible.

Verification (on the stored discrete matrices and the exact ZOH plant, both loops)
    closed-loop poles; upper and lower gain margins (the type-3 loop is conditionally
    stable: the phase passes -180 deg below the crossover too), phase margin, delay margin,
    modulus margin; gamma achieved on the unit circle (weights at w = (2/T) j tan(wT/2));
    crossover, S and T bandwidths; |S|, |T|, |K S|, |S G| at the disturbance (0.1, 1 mHz)
    and noise (0.1, 1 Hz) frequencies; time-domain: peak torque for an e_ref error step,
    torque-step and reference-ramp responses; noise budgets (rms) from the thruster /
    drive torque noise, the raw star tracker and the MOSA2 angle sensor; the coupled
    platform-z / MOSA2 loop with both controllers. Requirements that fail make the program
    exit non-zero: stability, GM >= 6 dB (both sides), PM >= 30 deg, bandwidth in range,
    integrator present and the torque-step error settled to 1 % of its peak within
    ``settle_max_s``, the effort limits, |T(0.1 Hz)| <= -20 dB, roll-off of K,
    coupled loop stable.

Reproducibility (``--check``)
    The synthesis is deterministic; the file stores floats as their shortest round-trip
    repr, so on one machine a re-run is bit-identical. ``--check`` re-synthesises with the
    committed gamma (gamma_opt from a bisection could differ in its last step on another
    machine) and compares every matrix entry: |delta| <= 1e-6 * max|M| (per matrix).
    Different BLAS/LAPACK builds change results by rounding (1e-16) amplified by the
    Riccati conditioning (rcond >= 1e-5 checked): < 1e-10; a design-relevant change (0.1 %
    in an inertia or a weight) moves A by >= 1e-5 and B, C by >= 2e-4 (relative).
    gamma_opt is compared to 1e-2.
"""
from __future__ import annotations

import argparse
import math
import sys
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import scipy.linalg as sla

from gw_dynamics.framework.params import ConfigError, get_float, get_int, get_vector, load_node_params

DEFAULT_OUT = Path(__file__).resolve().parent.parent / 'config' / 'controller.yaml'
NODE_FQN = '/sc_a/dfacs'
CHECK_RTOL = 1e-6
GAMMA_OPT_RTOL = 1e-2
HSV_REL_TOL = 1e-7


# ------------------------------------------------------------------ design specification
@dataclass(frozen=True)
class LoopSpec:
    """Weights (from the physical scales) and requirements of one loop."""
    name: str
    inertia: float              # plant inertia [kg m^2]
    torque_max: float           # actuator limit used by the controller's clip [N m]
    e_ref: float                # error scale [rad]
    u_ref: float                # torque allowed for an e_ref error [N m] -> W2 = e_ref/u_ref
    d_ref: float                # torque-disturbance scale [N m] -> Wd = d_ref/e_ref
    w_b: float                  # W1 corner [rad/s]
    m1: float = 2.0
    a1: float = 1e-4
    w_t_rel: float = 4.0
    m3: float = 2.0
    a3: float = 0.1
    w_r_rel: float = 5.0
    zeta_r: float = 0.7
    eps_rel: float = 1e-3
    gamma_backoff: float = 1.1
    # requirements
    f_bw_range_hz: tuple = (0.008, 0.05)     # closed-loop (T, -3 dB) bandwidth
    pm_min_deg: float = 30.0
    gm_min_db: float = 6.0
    step_effort_max: float = 1e-5            # peak |u| for an e_ref error step [N m]
    ks_max: float = math.inf                 # ||K S||_inf [N m/rad]
    t_01hz_max_db: float = 0.0               # |T(0.1 Hz)|
    settle_max_s: float = 2000.0             # torque-step error within 1 % of its peak
    ramp_rate: float = 0.0                   # reference ramp for the type-3 check [rad/s]
    inertias: tuple = ()                     # all inertias the design must hold for

    @property
    def k_max(self) -> float:
        return self.u_ref / self.e_ref

    @property
    def w_d(self) -> float:
        return self.d_ref / self.e_ref

    @property
    def eps(self) -> float:
        return self.eps_rel * self.w_b

    @property
    def w_t(self) -> float:
        return self.w_t_rel * self.w_b

    @property
    def w_r(self) -> float:
        return self.w_r_rel * self.w_b


@dataclass
class Physics:
    dt: float
    j_axes: list
    j_pivot: float
    mosa_torque_max: float
    thruster_torque_asd: list          # per body axis [N m/rtHz]
    mosa_torque_asd: float
    star_tracker_sigma: float          # per sample [rad]
    mosa_sensor_asd: float             # [rad/rtHz]
    alloc_torque_capacity: float       # pure-torque capacity of the allocation, min over axes


def load_config(files=None) -> dict:
    """Parameters DFACS sees (controller.yaml itself excluded: a stale or broken file must
    not block its regeneration)."""
    if files is None:
        from gw_dynamics.runner.spec import config_files
        files = [f for f in config_files() if f.name != 'controller.yaml']
    return load_node_params(files, NODE_FQN)


def physics_from_params(p) -> Physics:
    """The design's plant: the on-board database (``onboard.*``), as for the flight code."""
    from gw_dfacs.allocation import ThrusterAllocator
    dt = get_int(p, 'sim.step_ns', min=1) * 1e-9
    j_axes = get_vector(p, 'onboard.spacecraft.inertia_diag_kgm2', 3)
    jm = get_vector(p, 'onboard.spacecraft.mosa2.inertia_diag_kgm2', 3)[2]
    c = get_vector(p, 'onboard.spacecraft.mosa2.com_from_pivot_t2_m', 3)
    m = get_float(p, 'onboard.spacecraft.mosa2.mass_kg', positive=True)
    alloc = ThrusterAllocator.from_params(p)
    bt = alloc.B[3:]                                     # torque rows, N m per N
    sig_thr = get_float(p, 'onboard.spacecraft.thrusters.noise_asd_n', min=0.0)
    cap = []
    for i in range(3):
        w = np.zeros(6)
        w[3 + i] = 1.0
        delta = alloc.pinv @ w
        cap.append(min((alloc.f_max - alloc.bias) / delta.max(), (alloc.bias - alloc.f_min) / -delta.min()))
    return Physics(
        dt=dt, j_axes=j_axes, j_pivot=jm + m * (c[0] ** 2 + c[1] ** 2),
        mosa_torque_max=get_float(p, 'onboard.spacecraft.mosa2.torque_max_nm', positive=True),
        thruster_torque_asd=(sig_thr * np.sqrt(np.sum(bt ** 2, axis=1))).tolist(),
        mosa_torque_asd=get_float(p, 'onboard.spacecraft.mosa2.torque_noise_asd_nm', min=0.0),
        star_tracker_sigma=get_float(p, 'onboard.sensors.star_tracker.mean_abs_error_rad', positive=True)
        * math.sqrt(math.pi / 2),
        mosa_sensor_asd=get_float(p, 'onboard.sensors.mosa_angle.asd_rad', min=0.0),
        alloc_torque_capacity=float(min(cap)))


def loop_specs(ph: Physics) -> dict[str, LoopSpec]:
    """The design choices (reasoning in the module docstring)."""
    # one design for the three axes (their geometric mean if they differ; each is verified)
    j_att = ph.j_axes[0] if len(set(ph.j_axes)) == 1 else float(np.exp(np.mean(np.log(ph.j_axes))))
    att = LoopSpec(
        name='attitude', inertia=j_att, torque_max=1e-5,
        e_ref=1e-5, u_ref=1e-5, d_ref=2e-7, w_b=0.035,
        f_bw_range_hz=(0.008, 0.05), step_effort_max=1e-5, ks_max=2.0,
        t_01hz_max_db=-20.0, settle_max_s=1500.0, ramp_rate=2e-7, inertias=tuple(ph.j_axes))
    mosa = LoopSpec(
        name='mosa2', inertia=ph.j_pivot, torque_max=ph.mosa_torque_max,
        e_ref=1e-5, u_ref=1e-6, d_ref=1e-8, w_b=0.1,
        f_bw_range_hz=(0.01, 0.1), step_effort_max=1e-6,
        ks_max=0.15, t_01hz_max_db=-20.0, settle_max_s=600.0, ramp_rate=1e-8,
        inertias=(ph.j_pivot,))
    return {'attitude': att, 'mosa2': mosa}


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


# ------------------------------------------------------------------ verification
def zoh_plant(J: float, T: float):
    """Exact ZOH discretisation of 1/(J s^2): x = [angle, rate]."""
    return (np.array([[1.0, T], [0.0, 1.0]]), np.array([T * T / (2 * J), T / J]),
            np.array([1.0, 0.0]))


def freq_ss(A, B, C, D, z):
    """SISO frequency response C (zI - A)^-1 B + D at the points z (vectorised)."""
    n = A.shape[0]
    M = z[:, None, None] * np.eye(n)[None] - A[None]
    x = np.linalg.solve(M, np.broadcast_to(B.reshape(1, n, 1), (len(z), n, 1)).astype(complex))
    return (C.reshape(1, 1, n) @ x)[:, 0, 0] + D


def closed_loop(res_or_mats, J: float, T: float):
    """Discrete closed loop of the controller (DFACS convention) and the exact ZOH plant.
    Inputs [r, d] (reference angle, torque disturbance), outputs [e = y - r, u, y]."""
    A, B, C, D = res_or_mats
    Ap, Bp, Cp = zoh_plant(J, T)
    n, npl = A.shape[0], 2
    Acl = np.zeros((npl + n, npl + n))
    Acl[:npl, :npl] = Ap + D * np.outer(Bp, Cp)
    Acl[:npl, npl:] = np.outer(Bp, C)
    Acl[npl:, :npl] = np.outer(B, Cp)
    Acl[npl:, npl:] = A
    Bcl = np.zeros((npl + n, 2))
    Bcl[:npl, 0] = -D * Bp
    Bcl[npl:, 0] = -B
    Bcl[:npl, 1] = Bp
    Ccl = np.zeros((3, npl + n))
    Dcl = np.zeros((3, 2))
    Ccl[0, :npl] = Cp
    Dcl[0, 0] = -1.0
    Ccl[1, :npl] = D * Cp
    Ccl[1, npl:] = C
    Dcl[1, 0] = -D
    Ccl[2, :npl] = Cp
    return Acl, Bcl, Ccl, Dcl


def simulate(Acl, Bcl, Ccl, Dcl, r, d):
    x = np.zeros(Acl.shape[0])
    out = np.empty((len(r), Ccl.shape[0]))
    for k in range(len(r)):
        w = np.array([r[k], d[k]])
        out[k] = Ccl @ x + Dcl @ w
        x = Acl @ x + Bcl @ w
    return out


def h2_rms(Acl, bcol, crow, dval=0.0) -> float:
    """rms output per unit-variance white input sample (discrete H2 norm)."""
    Pg = sla.solve_discrete_lyapunov(Acl, np.outer(bcol, bcol))
    return float(math.sqrt(max(crow @ Pg @ crow + dval ** 2, 0.0)))


def margins(L, w):
    """Gain (upper/lower) and phase margins of a loop L(e^jwT) sampled at w (rad/s)."""
    mag = np.abs(L)
    ph = np.degrees(np.unwrap(np.angle(L)))
    out = {'pm_deg': math.inf, 'f_c_hz': [], 'gm_up_db': math.inf, 'gm_lo_db': -math.inf}
    lm = np.log(mag)
    for i in np.where(np.diff(np.sign(lm)) != 0)[0]:
        t = lm[i] / (lm[i] - lm[i + 1])
        wc = w[i] * (w[i + 1] / w[i]) ** t
        phc = ph[i] + t * (ph[i + 1] - ph[i])
        pm = (phc + 180.0) % 360.0
        pm = pm - 360.0 if pm > 180.0 else pm
        out['f_c_hz'].append(wc / (2 * math.pi))
        if abs(pm) < abs(out['pm_deg']):
            out['pm_deg'] = pm
            out['w_c'] = wc
    k = np.floor((ph + 180.0) / 360.0)
    for i in np.where(np.diff(k) != 0)[0]:
        target = 360.0 * max(k[i], k[i + 1]) - 180.0
        t = (target - ph[i]) / (ph[i + 1] - ph[i])
        g = -20 * math.log10(math.exp(lm[i] + t * (lm[i + 1] - lm[i])))
        if g > 0:
            out['gm_up_db'] = min(out['gm_up_db'], g)
        else:
            out['gm_lo_db'] = max(out['gm_lo_db'], g)
    return out


def verify_loop(res: LoopResult, ph: Physics) -> None:
    sp, T = res.spec, ph.dt
    A, B, C, D = res.a, res.b, res.c, res.d
    m: dict = {}
    fails: list = []
    w = np.logspace(-6, math.log10(math.pi / T) - 1e-6, 30000)
    z = np.exp(1j * w * T)
    Kf = freq_ss(A, B, C, D, z)                 # DFACS convention (u = K e, e = y - r)
    Kmix = -Kf
    w1, w2, w3, f = weights(sp)
    ww = 1j * (2 / T) * np.tan(w * T / 2)       # w-plane frequency of each z
    W1, W2, W3, F = (np.asarray(x(ww)).ravel() for x in (w1, w2, w3, f))
    worst = {}
    for J in sorted(set(sp.inertias) | {sp.inertia}):
        G = T * T * (z + 1) / (2 * J * (z - 1) ** 2)
        L = Kmix * G
        S = 1 / (1 + L)
        Tc = L * S
        mg = margins(L, w)
        Acl, Bcl, Ccl, Dcl = closed_loop((A, B, C, D), J, T)
        rho = float(np.max(np.abs(np.linalg.eigvals(Acl))))
        worst[J] = (rho, mg)
        if J == sp.inertia:
            m['closed_loop_spectral_radius'] = rho
            m.update({k: v for k, v in mg.items() if k != 'w_c'})
            m['delay_margin_s'] = math.radians(mg['pm_deg']) / mg['w_c']
            m['modulus_margin'] = float(1 / np.max(np.abs(S)))
            m['s_peak_db'] = float(20 * np.log10(np.max(np.abs(S))))
            m['t_peak_db'] = float(20 * np.log10(np.max(np.abs(Tc))))
            m['ks_peak_nm_per_rad'] = float(np.max(np.abs(Kf * S)))
            iS = int(np.argmax(np.abs(S) > 1 / math.sqrt(2)))
            iT = int(np.where(np.abs(Tc) > 1 / math.sqrt(2))[0][-1])
            m['f_bw_s_hz'] = float(w[iS] / (2 * math.pi))
            m['f_bw_t_hz'] = float(w[iT + 1] / (2 * math.pi))
            Kd = Kmix / F
            blocks = np.stack([W1 * S, W1 * S * G * sp.w_d, W2 * Kd * S, W2 * Kd * S * G * sp.w_d,
                               W3 * Tc, W3 * S * G * sp.w_d], axis=-1).reshape(-1, 3, 2)
            m['gamma_achieved'] = float(np.max(np.linalg.svd(blocks, compute_uv=False)[:, 0]))
            tab = {}
            for fhz in (1e-4, 1e-3, 1e-2, 0.1, 1.0):
                i = int(np.argmin(np.abs(w - 2 * math.pi * fhz)))
                tab[f'{fhz:g}'] = {'s_db': float(20 * np.log10(abs(S[i]))),
                                   't_db': float(20 * np.log10(abs(Tc[i]))),
                                   'ks_nm_per_rad': float(abs(Kf[i] * S[i])),
                                   'sg_rad_per_nm': float(abs(S[i] * G[i])),
                                   'k_nm_per_rad': float(abs(Kf[i]))}
            m['at_hz'] = tab
            m['k_peak_nm_per_rad'] = float(np.max(np.abs(Kf)))
            m['k_1hz_rel'] = tab['1']['k_nm_per_rad'] / m['k_peak_nm_per_rad']
            # time domain on the discrete loop
            n = int(round(4000.0 / T))
            zero = np.zeros(n)
            y = simulate(Acl, Bcl, Ccl, Dcl, np.full(n, sp.e_ref), zero)
            m['step_effort_peak_nm'] = float(np.max(np.abs(y[:, 1])))
            y = simulate(Acl, Bcl, Ccl, Dcl, zero, np.full(n, sp.d_ref))
            e = np.abs(y[:, 0])
            ip = int(np.argmax(e))
            late = np.where(e > 0.01 * e[ip])[0]
            m['dist_step_peak_rad'] = float(e[ip])
            m['dist_step_settle_1pct_s'] = float((late[-1] + 1) * T)
            m['dist_step_final_rad'] = float(e[-1])
            if sp.ramp_rate > 0:
                y = simulate(Acl, Bcl, Ccl, Dcl, sp.ramp_rate * T * np.arange(n), zero)
                m['ramp_peak_error_rad'] = float(np.max(np.abs(y[:, 0])))
                m['ramp_final_error_rad'] = float(abs(y[-1, 0]))
            # noise budgets (rms)
            if sp.name == 'attitude':
                sig_t = max(ph.thruster_torque_asd) / math.sqrt(2 * T)
                m['rms_att_from_thruster_noise_rad'] = sig_t * h2_rms(Acl, Bcl[:, 1], Ccl[2])
                m['rms_torque_from_star_tracker_nm'] = ph.star_tracker_sigma * h2_rms(
                    Acl, Bcl[:, 0], Ccl[1], Dcl[1, 0])
                m['rms_att_from_star_tracker_rad'] = ph.star_tracker_sigma * h2_rms(
                    Acl, Bcl[:, 0], Ccl[2])
            else:
                sig_m = ph.mosa_torque_asd / math.sqrt(2 * T)
                sig_s = ph.mosa_sensor_asd / math.sqrt(2 * T)
                m['rms_angle_from_drive_noise_rad'] = sig_m * h2_rms(Acl, Bcl[:, 1], Ccl[2])
                m['rms_angle_from_sensor_noise_rad'] = sig_s * h2_rms(Acl, Bcl[:, 0], Ccl[2])
                m['rms_torque_from_sensor_noise_nm'] = sig_s * h2_rms(
                    Acl, Bcl[:, 0], Ccl[1], Dcl[1, 0])
    m['axes'] = {f'{J:g}': {'spectral_radius': r, 'pm_deg': g['pm_deg'],
                            'gm_up_db': g['gm_up_db'], 'gm_lo_db': g['gm_lo_db']}
                 for J, (r, g) in worst.items()}

    def req(ok, text):
        if not ok:
            fails.append(f'{sp.name}: {text}')
    for J, (rho, mg) in worst.items():
        req(rho < 1.0, f'closed loop unstable for J = {J} (|z| = {rho})')
        req(mg['pm_deg'] >= sp.pm_min_deg,
            f'phase margin {mg["pm_deg"]:.1f} deg < {sp.pm_min_deg} (J = {J})')
        req(mg['gm_up_db'] >= sp.gm_min_db,
            f'upper gain margin {mg["gm_up_db"]:.1f} dB < {sp.gm_min_db} (J = {J})')
        req(mg['gm_lo_db'] <= -sp.gm_min_db,
            f'lower gain margin {mg["gm_lo_db"]:.1f} dB > -{sp.gm_min_db} (J = {J})')
    lo, hi = sp.f_bw_range_hz
    req(lo <= m['f_bw_t_hz'] <= hi, f'bandwidth {m["f_bw_t_hz"]:.4f} Hz outside [{lo}, {hi}] Hz')
    req(A[0, 0] == 1.0 and not np.any(A[0, 1:]), 'no integrator')
    req(m['dist_step_settle_1pct_s'] <= sp.settle_max_s,
        f'torque-step error not within 1 % of its peak after {sp.settle_max_s} s '
        f'({m["dist_step_settle_1pct_s"]:.0f} s)')
    req(m['step_effort_peak_nm'] <= sp.step_effort_max,
        f'a {sp.e_ref} rad error step costs {m["step_effort_peak_nm"]:.3g} N m > '
        f'{sp.step_effort_max}')
    req(m['ks_peak_nm_per_rad'] <= sp.ks_max,
        f'||K S|| = {m["ks_peak_nm_per_rad"]:.3g} > {sp.ks_max}')
    req(m['at_hz']['0.1']['t_db'] <= sp.t_01hz_max_db,
        f'|T(0.1 Hz)| = {m["at_hz"]["0.1"]["t_db"]:.1f} dB > {sp.t_01hz_max_db} dB')
    req(m['k_1hz_rel'] <= 0.1,
        f'controller does not roll off (|K(1 Hz)| / max |K| = {m["k_1hz_rel"]:.2f})')
    if sp.ramp_rate > 0:
        req(m['ramp_final_error_rad'] <= 1e-3 * m['ramp_peak_error_rad'] + 1e-12,
            'steady-state error to a reference ramp')
    req(m['gamma_achieved'] <= 1.1 * res.gamma,
        f'gamma achieved {m["gamma_achieved"]:.3f} >> design {res.gamma}')
    res.metrics, res.failures = m, fails


def coupled_check(att: LoopResult, mosa: LoopResult, ph: Physics) -> dict:
    """Platform z axis + MOSA2 (relative angle) coupled through the MOSA2 inertia, both
    controllers closed, exact ZOH: M q'' = [T_thr, T_m], q = [theta_z, alpha]."""
    T = ph.dt
    jz, jp = ph.j_axes[2], ph.j_pivot
    M = np.array([[jz + jp, jp], [jp, jp]])
    Ac = np.zeros((4, 4))
    Ac[:2, 2:] = np.eye(2)
    Bc = np.zeros((4, 2))
    Bc[2:] = np.linalg.inv(M)
    E = sla.expm(np.block([[Ac, Bc], [np.zeros((2, 6))]]) * T)
    Ap, Bp = E[:4, :4], E[:4, 4:]
    ks = [(att.a, att.b, att.c, att.d), (mosa.a, mosa.b, mosa.c, mosa.d)]
    n = [k[0].shape[0] for k in ks]
    N = 4 + sum(n)
    Acl = np.zeros((N, N))
    Acl[:4, :4] = Ap
    off = 4
    for j, (a, b, c, d) in enumerate(ks):
        cy = np.zeros(4)
        cy[j] = 1.0
        Acl[:4, :4] += d * np.outer(Bp[:, j], cy)
        Acl[:4, off:off + n[j]] = np.outer(Bp[:, j], c)
        Acl[off:off + n[j], :4] = np.outer(b, cy)
        Acl[off:off + n[j], off:off + n[j]] = a
        off += n[j]
    rho = float(np.max(np.abs(np.linalg.eigvals(Acl))))
    return {'spectral_radius': rho, 'stable': rho < 1.0}


# ------------------------------------------------------------------ whole design
@dataclass
class Design:
    physics: Physics
    loops: dict
    coupled: dict
    wall_s: float
    failures: list


def synthesize(params=None, gammas: dict | None = None) -> Design:
    t0 = time.perf_counter()
    ph = physics_from_params(load_config() if params is None else params)
    specs = loop_specs(ph)
    loops = {}
    for name, sp in specs.items():
        loops[name] = synthesize_loop(sp, ph.dt, None if gammas is None else gammas.get(name))
        verify_loop(loops[name], ph)
    coupled = coupled_check(loops['attitude'], loops['mosa2'], ph)
    fails = [f for r in loops.values() for f in r.failures]
    if not coupled['stable']:
        fails.append(f'coupled platform/MOSA2 loop unstable (|z| = {coupled["spectral_radius"]})')
    return Design(ph, loops, coupled, time.perf_counter() - t0, fails)


# ------------------------------------------------------------------ output
def _f(x) -> str:
    x = float(x)
    if not math.isfinite(x):
        raise ValueError(f'non-finite value {x} cannot be written')
    r = repr(x)
    return r if any(ch in r for ch in '.e') else r + '.0'


def _flist(xs, indent: int, per_line: int) -> str:
    xs = [_f(x) for x in xs]
    lines = [', '.join(xs[i:i + per_line]) for i in range(0, len(xs), per_line)]
    return '[' + (',\n' + ' ' * indent).join(lines) + ']'


HEADER = """\
# H-infinity controllers of the SC attitude (3 identical body axes) and MOSA2 pointing loops,
# evaluated by gw_dfacs.hinf (x[k+1] = A x + B e, u = C x + D e at the 0.1 s step; e =
# estimate - reference [rad], u = torque [N m]; matrices row-major).
# GENERATED by gw_dfacs/gw_dfacs/synthesis.py -- do not edit by hand. Regenerate with
#     scripts/synthesize_hinf.sh            (writes this file; exits non-zero on a failed requirement)
#     scripts/synthesize_hinf.sh --check    (re-synthesises and compares with this file)
# Design (reasoning in synthesis.py's docstring): mixed-sensitivity H-infinity (python-control +
# slycot SB10FD) on the exact ZOH plant 1/(J s^2) written in the w-plane (Tustin back to z:
# exact), plant poles shifted by eps into the right half plane for the solver and the
# controller shifted back (all closed-loop poles Re(w) < -eps), roll-off filter F absorbed in
# the plant, near-integrator moved to z = 1 (zero steady-state error to constant torques and
# reference ramps), minimal balanced realisation.
# Weights, per loop (values under design.weights):
#   W1 = (s/M1 + w_B)/(s + A1 w_B)  performance, |S| <= gamma/|W1|: disturbance rejection below
#        w_B, |S| <= 2 at high frequency (M1 = 2: modulus margin 0.5), A1 = 1e-4 (integral action).
#   W2 = e_ref/u_ref on the command before F = w_r^2/(s^2 + 2 zeta_r w_r s + w_r^2), w_r = 5 w_B:
#        effort; the weight on the torque, W2/F, rises 40 dB/dec above w_r -> roll-off.
#        attitude: 1e-5 rad may cost 1e-5 N m (thruster attitude authority);
#        mosa2: 0.1 N m/rad, so sensor noise x |KS| stays far below the thruster torque noise.
#   W3 = (s + w_T/M3)/(A3 s + w_T), w_T = 4 w_B  robustness / noise: |T| <= 2, rolling off to 0.1.
#   Wd = d_ref/e_ref  torque disturbance at the plant input (SRP 2e-7 N m for the attitude;
#        1e-8 N m for MOSA2): makes the integral action effective (torque steps settle).
#   w_B: attitude 0.035 rad/s (bandwidth ~0.01 Hz: J = 450 kg m^2 ties bandwidth to torque, and a
#        1e-5 rad error must stay within 1e-5 N m); MOSA2 0.1 rad/s (J_p = 2.6 kg m^2).
#   gamma = 1.1 gamma_opt (central suboptimal controller); gamma_opt > 1 because the weights are
#        set at the physical scales and jointly ask slightly more than the plant allows; the
#        requirements (margins, bandwidth, effort, settling) are verified on the final loop.
"""


def _loop_yaml(r: LoopResult, ind: str) -> list[str]:
    sp, m = r.spec, r.metrics
    n = r.a.shape[0]
    i2 = ind + '  '
    out = [f'{ind}{sp.name}:',
           f'{i2}n_states: {n}',
           f'{i2}a: ' + _flist(r.a.ravel(), len(i2) + 4, n),
           f'{i2}b: ' + _flist(r.b, len(i2) + 4, n),
           f'{i2}c: ' + _flist(r.c, len(i2) + 4, n),
           f'{i2}d: [{_f(r.d)}]',
           f'{i2}integrator_state: 0',
           f'{i2}torque_max_nm: {_f(sp.torque_max)}',
           f'{i2}plant_inertia_kgm2: {_f(sp.inertia)}',
           f'{i2}design:']
    i3 = i2 + '  '
    i4 = i3 + '  '
    vals = [('gamma', r.gamma), ('gamma_opt', r.gamma_opt),
            ('gamma_achieved', m['gamma_achieved']),
            ('phase_margin_deg', m['pm_deg']), ('gain_margin_upper_db', m['gm_up_db']),
            ('gain_margin_lower_db', m['gm_lo_db']), ('delay_margin_s', m['delay_margin_s']),
            ('modulus_margin', m['modulus_margin']), ('crossover_hz', m['f_c_hz'][0]),
            ('bandwidth_s_hz', m['f_bw_s_hz']), ('bandwidth_t_hz', m['f_bw_t_hz']),
            ('ks_peak_nm_per_rad', m['ks_peak_nm_per_rad']),
            ('step_effort_peak_nm', m['step_effort_peak_nm']),
            ('closed_loop_spectral_radius', m['closed_loop_spectral_radius'])]
    out += [f'{i3}{k}: {_f(v)}' for k, v in vals]
    out += [f'{i3}order_full: {r.n_full}',
            f'{i3}near_integrator_pole_radps: {_f(r.near_integrator_pole)}',
            f"{i3}method: 'mixed-sensitivity Hinf (SB10FD), w-plane of the ZOH plant, Tustin'",
            f'{i3}weights:']
    wts = [('w_b_radps', sp.w_b), ('m1', sp.m1), ('a1', sp.a1), ('e_ref_rad', sp.e_ref),
           ('u_ref_nm', sp.u_ref), ('w2_rad_per_nm', 1 / sp.k_max), ('d_ref_nm', sp.d_ref),
           ('wd_nm_per_rad', sp.w_d), ('w_t_radps', sp.w_t), ('m3', sp.m3), ('a3', sp.a3),
           ('w_r_radps', sp.w_r), ('zeta_r', sp.zeta_r), ('eps_radps', sp.eps)]
    out += [f'{i4}{k}: {_f(v)}' for k, v in wts]
    return out


def to_yaml(d: Design) -> str:
    att, mosa = d.loops['attitude'], d.loops['mosa2']
    lines = [HEADER.rstrip('\n'),
             '# Achieved on the discrete loop with the exact ZOH plant:']
    for r in (att, mosa):
        m = r.metrics
        lines.append(f'#   {r.spec.name}: gamma {m["gamma_achieved"]:.3f}, PM {m["pm_deg"]:.1f} deg, '
                     f'GM +{m["gm_up_db"]:.1f}/{m["gm_lo_db"]:.1f} dB, '
                     f'bandwidth {m["f_bw_t_hz"] * 1e3:.1f} mHz, {r.a.shape[0]} states.')
    lines += ['/**:', '  ros__parameters:', '    dfacs:', '      hinf:',
              f'        dt_s: {_f(d.physics.dt)}',
              '        inertia_tolerance_rel: 0.1   # load_controllers refuses a design this far '
              'off the spacecraft inertias']
    for r in (att, mosa):
        lines += _loop_yaml(r, '        ')
    return '\n'.join(lines) + '\n'


def read_committed(path: Path) -> dict:
    from gw_dynamics.framework.params import read_params_file, unflatten
    flat = read_params_file(path).get('/**', {})
    return unflatten(flat)


def compare(d: Design, committed: dict) -> list[str]:
    """Differences between a fresh design and committed parameters (empty: reproduced)."""
    diffs = []
    try:
        hinf = committed['dfacs']['hinf']
    except KeyError:
        return ['committed file has no dfacs.hinf group']
    for name, r in d.loops.items():
        c = hinf.get(name)
        if c is None:
            diffs.append(f'{name}: missing')
            continue
        n = r.a.shape[0]
        if c.get('n_states') != n:
            diffs.append(f'{name}: n_states {c.get("n_states")} != {n}')
            continue
        for key, new in (('a', r.a.ravel()), ('b', r.b), ('c', r.c), ('d', np.array([r.d]))):
            old = np.asarray(c.get(key, []), dtype=float)
            if old.shape != new.shape:
                diffs.append(f'{name}.{key}: shape {old.shape} != {new.shape}')
                continue
            dev = float(np.max(np.abs(old - new)))
            scale = float(np.max(np.abs(new)))
            if dev > CHECK_RTOL * scale:
                diffs.append(f'{name}.{key}: max deviation {dev:.3g} > '
                             f'{CHECK_RTOL:g} x {scale:.3g}')
        g_old = c.get('design', {}).get('gamma_opt')
        if g_old is None or abs(g_old / r.gamma_opt - 1) > GAMMA_OPT_RTOL:
            diffs.append(f'{name}: gamma_opt {g_old} != {r.gamma_opt:.4f}')
    return diffs


def report(d: Design) -> str:
    ph = d.physics
    arr = np.array2string
    out = [f'step {ph.dt} s; attitude inertias {ph.j_axes} kg m^2; '
           f'MOSA2 pivot inertia {ph.j_pivot:.4g} kg m^2',
           f'thruster torque noise per axis {[f"{x:.3g}" for x in ph.thruster_torque_asd]} N m/rtHz; '
           f'allocation pure-torque capacity {ph.alloc_torque_capacity:.3g} N m '
           '(attitude budget 1e-5 N m)']
    for name, r in d.loops.items():
        m, sp = r.metrics, r.spec
        out += [
            f'--- {name}: order {r.a.shape[0]} (full {r.n_full}, '
            f'Hankel SVs {arr(np.array(r.hsv), precision=3)})',
            f'    gamma_opt {r.gamma_opt:.4f}, design gamma {r.gamma:.4f}, '
            f'achieved (discrete) {m["gamma_achieved"]:.4f}; rcond {arr(np.array(r.rcond), precision=2)}; '
            f'near-integrator {r.near_integrator_pole:.3g} rad/s -> 0',
            f'    closed loop |z|max {m["closed_loop_spectral_radius"]:.6f}; PM {m["pm_deg"]:.1f} deg; '
            f'GM +{m["gm_up_db"]:.1f} / {m["gm_lo_db"]:.1f} dB; delay margin {m["delay_margin_s"]:.1f} s',
            f'    modulus margin {m["modulus_margin"]:.2f} (|S| peak {m["s_peak_db"]:.1f} dB, '
            f'|T| peak {m["t_peak_db"]:.1f} dB); crossover {m["f_c_hz"][0] * 1e3:.2f} mHz; '
            f'bandwidth S {m["f_bw_s_hz"] * 1e3:.2f} mHz, T {m["f_bw_t_hz"] * 1e3:.2f} mHz',
            f'    ||KS|| {m["ks_peak_nm_per_rad"]:.3g} N m/rad; {sp.e_ref:g} rad step -> peak torque '
            f'{m["step_effort_peak_nm"]:.3g} N m',
            f'    torque step {sp.d_ref:g} N m: peak error {m["dist_step_peak_rad"]:.3g} rad, within 1 % '
            f'after {m["dist_step_settle_1pct_s"]:.0f} s, at 4000 s {m["dist_step_final_rad"]:.2g} rad']
        if 'ramp_final_error_rad' in m:
            out.append(f'    reference ramp {sp.ramp_rate:g} rad/s: peak error '
                       f'{m["ramp_peak_error_rad"]:.3g} rad, at 4000 s {m["ramp_final_error_rad"]:.2g} rad')
        for f, v in m['at_hz'].items():
            out.append(f'    f = {f:>6} Hz: |S| {v["s_db"]:7.1f} dB  |T| {v["t_db"]:7.1f} dB  '
                       f'|KS| {v["ks_nm_per_rad"]:.3g} N m/rad  |SG| {v["sg_rad_per_nm"]:.3g} rad/N m')
        out += [f'    {k}: {v:.3g}' for k, v in m.items() if k.startswith('rms_')]
        if len(m['axes']) > 1:
            out.append(f'    per-inertia: {m["axes"]}')
    out.append(f'--- coupled platform-z / MOSA2 loop: |z|max {d.coupled["spectral_radius"]:.6f}')
    out.append(f'synthesis + verification wall time {d.wall_s:.1f} s')
    return '\n'.join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog='python -m gw_dfacs.design.synthesis',
        description='Mixed-sensitivity H-infinity design of the DFACS attitude and MOSA2 loops; '
                    'writes gw_dfacs/config/controller.yaml (exit status 1 if a requirement fails).')
    ap.add_argument('--out', type=Path, default=DEFAULT_OUT,
                    help=f'output file (default {DEFAULT_OUT})')
    ap.add_argument('--check', action='store_true',
                    help='re-run the synthesis with the gamma of the existing file and compare the '
                         f'matrices (|delta| <= {CHECK_RTOL:g} x max|M|) instead of writing it')
    ap.add_argument('-q', '--quiet', action='store_true', help='no report')
    args = ap.parse_args(argv)
    try:
        gammas = None
        committed = None
        if args.check:
            committed = read_committed(args.out)
            try:
                gammas = {k: float(v['design']['gamma'])
                          for k, v in committed['dfacs']['hinf'].items() if isinstance(v, dict)}
            except (KeyError, TypeError, ValueError):
                print(f'{args.out}: no dfacs.hinf.<loop>.design.gamma to check against',
                      file=sys.stderr)
                return 1
        d = synthesize(gammas=gammas)
    except (ConfigError, RuntimeError) as exc:
        print(f'synthesis failed: {exc}', file=sys.stderr)
        return 1
    if not args.quiet:
        print(report(d))
    for f in d.failures:
        print(f'REQUIREMENT FAILED: {f}', file=sys.stderr)
    if args.check:
        diffs = compare(d, committed)
        for x in diffs:
            print(f'MISMATCH: {x}', file=sys.stderr)
        if not diffs and not args.quiet:
            print(f'{args.out}: reproduced (tolerance {CHECK_RTOL:g} relative)')
        return 1 if diffs or d.failures else 0
    if d.failures:
        print(f'{args.out} not written', file=sys.stderr)
        return 1
    args.out.write_text(to_yaml(d))
    if not args.quiet:
        print(f'wrote {args.out}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
