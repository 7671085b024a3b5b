"""H-infinity attitude and MOSA2 controllers at run time (no middleware; the step compiled in
:mod:`gw_dfacs.hinf_jit`).

The controllers are designed offline by :mod:`gw_dfacs.design.synthesis` (mixed-sensitivity
H-infinity, python-control + slycot) and stored in ``gw_dfacs/config/controller.yaml`` as
discrete state-space matrices at the simulation step (0.1 s, Tustin map of a w-plane design
on the exact zero-order-hold plant). Here they are only evaluated:

    x[k+1] = A x[k] + B e[k]
    u[k]   = sat(C x[k] + D e[k])

per channel (the attitude controller runs three identical copies, one per body axis; the
MOSA2 controller one). ``e`` is the error in the convention of the PID loops of
:mod:`gw_dfacs.controllers`: estimate minus reference (``att_err_rad``,
``alpha_mosa2_err_rad``) [rad]; ``u`` is the torque to apply [N m]. The negative-feedback
sign is inside the stored matrices (a positive error gives a restoring, negative torque).
``D`` is not zero: the command of step k uses the error of step k, as DFACS does (the
command is then held over [t_k, t_k+1)). The rate error is not an input: the lead the loop
needs is inside the controller (the estimated rate is not used by this law).

Saturation and anti-windup: the output is clipped to +-``torque_max_nm``. The controller has
exactly one integrator (the state ``integrator_state``, a row of ``A`` equal to the unit
vector, i.e. a pole at z = 1, which gives zero steady-state error to constant disturbance
torques and, with the double-integrator plant, to reference ramps). While the output is
clipped, that state is held (conditional integration) whenever its increment would push
the unclipped output further beyond the limit; the other states are those of stable
lead/roll-off filters and cannot wind up. Without saturation the controller is exactly the
linear system above.

Parameters (``dfacs.hinf.*``, written by the synthesis):

- ``dt_s``: the step the controllers were discretised at; must equal ``sim.step_ns`` when
  that is present;
- ``attitude.*`` and ``mosa2.*``: ``n_states`` (int), ``a`` (n*n floats, row-major), ``b``
  (n), ``c`` (n), ``d`` (1), ``integrator_state`` (int index, -1 for none),
  ``torque_max_nm`` (> 0), ``plant_inertia_kgm2`` (the inertia the loop was designed for;
  checked against ``spacecraft.inertia_diag_kgm2`` / the MOSA2 pivot inertia when those are
  present, within ``dfacs.hinf.inertia_tolerance_rel``).
"""
from __future__ import annotations

import math
from typing import Mapping

import numpy as np

from gw_dynamics.framework.params import ConfigError, get, get_float, get_int, get_vector

from gw_dfacs import hinf_jit as _J

LOOPS = ('attitude', 'mosa2')


class DiscreteController:
    """SISO discrete state-space controller, ``n_channels`` independent identical copies.

    ``step(e)`` takes the errors of the current step (scalar or shape ``(n_channels,)``) and
    returns the commands (same shape), advancing the state by one step.
    """

    def __init__(self, a, b, c, d, *, n_channels: int = 1, u_max: float | None = None,
                 integrator_state: int | None = None, name: str = 'controller'):
        self.name = name
        a = np.array(a, dtype=float)
        n = a.shape[0] if a.ndim == 2 else -1
        if a.ndim != 2 or a.shape != (n, n) or n < 1:
            raise ConfigError(f'{name}: A must be a non-empty square matrix, got shape {a.shape}')
        b = np.array(b, dtype=float).reshape(-1)
        c = np.array(c, dtype=float).reshape(-1)
        d = np.array(d, dtype=float).reshape(-1)
        if b.shape != (n,) or c.shape != (n,) or d.shape != (1,):
            raise ConfigError(f'{name}: with {n} states B and C need {n} elements and D one '
                              f'(SISO), got {b.size}, {c.size}, {d.size}')
        for label, m in (('A', a), ('B', b), ('C', c), ('D', d)):
            if not np.all(np.isfinite(m)):
                raise ConfigError(f'{name}: {label} has non-finite entries')
        if not isinstance(n_channels, int) or n_channels < 1:
            raise ConfigError(f'{name}: n_channels must be a positive integer, got {n_channels!r}')
        if u_max is not None and not (math.isfinite(u_max) and u_max > 0):
            raise ConfigError(f'{name}: u_max must be finite and > 0, got {u_max}')
        if integrator_state is not None:
            i = integrator_state
            if not 0 <= i < n:
                raise ConfigError(f'{name}: integrator_state {i} outside 0..{n - 1}')
            row = np.zeros(n)
            row[i] = 1.0
            if not np.array_equal(a[i], row):
                raise ConfigError(f'{name}: state {i} is not a decoupled integrator (row {i} of A '
                                  'must be the unit vector)')
        # every mode other than the integrator must be strictly stable
        others = [j for j in range(n) if j != integrator_state]
        if others:
            rho = max(abs(np.linalg.eigvals(a[np.ix_(others, others)])))
            if not rho < 1.0:
                raise ConfigError(f'{name}: A has a mode on or outside the unit circle '
                                  f'(|z| = {rho:.6g}) besides the integrator')
        self.A, self.B, self.C, self.D = a, b, c, float(d[0])
        self.n_states, self.n_channels = n, n_channels
        self.u_max = u_max
        self.i_int = integrator_state
        self.x = np.zeros((n, n_channels))
        self.saturated = np.zeros(n_channels, dtype=bool)

    def reset(self) -> None:
        """Zero the state (e.g. when the loop is (re)engaged)."""
        self.x[:] = 0.0
        self.saturated[:] = False

    def step(self, e):
        # np.ndim(e) == 0, without its cost
        scalar = not isinstance(e, (list, tuple, np.ndarray)) or (isinstance(e, np.ndarray) and e.ndim == 0)
        # a copy: the compiled step has one signature (a read-only record field, as decoded
        # from a message, would compile another at the first step)
        e = np.array(e, dtype=float).reshape(-1)
        if e.shape != (self.n_channels,):
            raise ValueError(f'{self.name}: expected {self.n_channels} errors, got {e.size}')
        u, self.x, sat = _J.step(self.A, self.B, self.C, self.D, self.x, e,
                                 -1.0 if self.u_max is None else float(self.u_max),
                                 -1 if self.i_int is None else int(self.i_int))
        if self.u_max is not None:
            self.saturated = sat
        return float(u[0]) if scalar else u

    def __call__(self, e, *_ignored):
        """Call like the PID loops, ``loop(err, rate_err)``; the rate is not used."""
        return self.step(e)


def _matrix(p: Mapping, base: str, key: str, n_expected: int) -> np.ndarray:
    name = f'{base}.{key}'
    v = get_vector(p, name)           # ConfigError for missing / non-numeric / non-finite
    if len(v) != n_expected:
        raise ConfigError(f'parameter {name} must have {n_expected} elements, got {len(v)}')
    return np.array(v, dtype=float)


def _require_group(p: Mapping, base: str) -> None:
    if not isinstance(get(p, base, None), Mapping):
        raise ConfigError(f'missing parameter group {base} (generate it with '
                          'scripts/synthesize_hinf.sh)')


def load_controller(p: Mapping, loop: str, n_channels: int) -> DiscreteController:
    base = f'dfacs.hinf.{loop}'
    _require_group(p, base)
    n = get_int(p, f'{base}.n_states', min=1, max=100)
    a = _matrix(p, base, 'a', n * n).reshape(n, n)
    b = _matrix(p, base, 'b', n)
    c = _matrix(p, base, 'c', n)
    d = _matrix(p, base, 'd', 1)
    i = get_int(p, f'{base}.integrator_state', min=-1, max=n - 1)
    u_max = get_float(p, f'{base}.torque_max_nm', positive=True)
    get_float(p, f'{base}.plant_inertia_kgm2', positive=True)
    return DiscreteController(a, b, c, d, n_channels=n_channels, u_max=u_max,
                              integrator_state=None if i < 0 else i, name=base)


def _check_consistency(p: Mapping) -> None:
    """The stored design must match the step and the inertias of the current parameters."""
    for loop in LOOPS:
        _require_group(p, f'dfacs.hinf.{loop}')
    dt = get_float(p, 'dfacs.hinf.dt_s', positive=True)
    step_ns = get(p, 'sim.step_ns', None)
    if step_ns is not None and abs(step_ns * 1e-9 - dt) > 1e-9 * dt:
        raise ConfigError(f'dfacs.hinf.dt_s = {dt} s but sim.step_ns = {step_ns}: the '
                          'controllers were discretised for another step; regenerate them '
                          '(scripts/synthesize_hinf.sh)')
    tol = get_float(p, 'dfacs.hinf.inertia_tolerance_rel', 0.1, positive=True, max=1.0)
    actual = {}
    if get(p, 'onboard.spacecraft.inertia_diag_kgm2', None) is not None:
        actual['attitude'] = get_vector(p, 'onboard.spacecraft.inertia_diag_kgm2', 3)
    if all(get(p, k, None) is not None for k in (
            'onboard.spacecraft.mosa2.inertia_diag_kgm2', 'onboard.spacecraft.mosa2.mass_kg',
            'onboard.spacecraft.mosa2.com_from_pivot_t2_m')):
        jm = get_vector(p, 'onboard.spacecraft.mosa2.inertia_diag_kgm2', 3)[2]
        r = get_vector(p, 'onboard.spacecraft.mosa2.com_from_pivot_t2_m', 3)
        m = get_float(p, 'onboard.spacecraft.mosa2.mass_kg', positive=True)
        actual['mosa2'] = [jm + m * (r[0] ** 2 + r[1] ** 2)]
    for loop, js in actual.items():
        j0 = get_float(p, f'dfacs.hinf.{loop}.plant_inertia_kgm2', positive=True)
        for j in js:
            if abs(j / j0 - 1.0) > tol:
                raise ConfigError(
                    f'dfacs.hinf.{loop} was designed for an inertia of {j0} kg m^2 but the '
                    f'spacecraft parameters give {j:.6g} kg m^2 (more than {tol:.0%} off): '
                    'regenerate controller.yaml with scripts/synthesize_hinf.sh')


def load_controllers(params: Mapping) -> dict[str, DiscreteController]:
    """``{'attitude': 3-channel controller (x, y, z body axes), 'mosa2': 1-channel}`` from
    the ``dfacs.hinf`` parameters; ConfigError with the offending key on any problem."""
    _check_consistency(params)
    return {'attitude': load_controller(params, 'attitude', 3),
            'mosa2': load_controller(params, 'mosa2', 1)}
