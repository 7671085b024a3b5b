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

import sys
import time
from dataclasses import dataclass
from pathlib import Path


from gw_dynamics.framework import cli
from gw_dynamics.framework.params import ConfigError

from gw_dfacs.design.controller_yaml import CHECK_RTOL, compare, read_committed, report, to_yaml
from gw_dfacs.design.solve import synthesize_loop
from gw_dfacs.design.spec import Physics, load_config, loop_specs, physics_from_params
from gw_dfacs.design.verify import coupled_check, verify_loop

DEFAULT_OUT = Path(__file__).resolve().parents[2] / 'config' / 'controller.yaml'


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


def main(argv=None) -> int:
    ap = cli.parser('synthesize_hinf', 'Mixed-sensitivity H-infinity design of the DFACS '
                    'attitude and MOSA2 loops (python-control + slycot); verifies the closed '
                    'loops and writes gw_dfacs/config/controller.yaml.',
                    'Here exit status 1 means: the synthesis failed, a requirement is missed, or (--check) '
                    'the committed file differs.', quiet_help='no design report')
    ap.add_argument('--out', type=Path, default=DEFAULT_OUT,
                    help=f'output file (default {DEFAULT_OUT})')
    ap.add_argument('--check', action='store_true',
                    help='re-run the synthesis with the gamma of the existing file and compare the '
                         f'matrices (|delta| <= {CHECK_RTOL:g} x max|M|) instead of writing it')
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
