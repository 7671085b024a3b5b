"""Point-ahead angles (PAA) of the six optical benches: reference paper section 3.2, eqs 9-11.

Numeric core: numpy and ``gw_dynamics`` only, never rclpy. Everything is vectorised over time.

Definitions (eqs 9-11)
----------------------
Bench ``b`` of spacecraft ``i`` points at ``j = remote_of(i, b)`` (``gw_dynamics.models.geometry``:
A1->B, A2->C, B1->C, B2->A, C1->A, C2->B). At time ``t`` (TDB s since the epoch):

* ``n_lr``: reversed direction of the incident beam, i.e. the unit vector from ``r_i(t)``
  towards ``r_j(t - dt_lr)``, the beam emitted by ``j`` at ``t - dt_lr`` arriving at ``i`` at
  ``t`` (``dt_lr`` from :func:`gw_dynamics.models.orbits.core.light_time_receive`, the exact form of eq 8);
* ``n_ls``: direction in which the bench must emit at ``t`` to hit ``j`` at ``t + dt_ls``,
  the unit vector from ``r_i(t)`` towards ``r_j(t + dt_ls)`` (:func:`light_time_emit`);
* PAA ``= arcsin |n_lr x n_ls|`` (eq 9), computed as ``atan2(|n_lr x n_ls|, n_lr . n_ls)``
  (the same angle below 90 deg, full precision at any size);
* plane S: spanned by the incident beams of the two benches of spacecraft ``i`` (``n_lr`` of
  bench 1 and of bench 2). Its normal is oriented as the body axis z_b of eq 12 with the
  desired axes taken as the incident directions, ``V_S1 = n_lr(bench 1)``,
  ``V_S2 = n_lr(bench 2)``: ``e_z = V_S2 x V_S1 / |...|`` (:func:`plane_normal`). For this
  constellation (A -> B -> C counter-clockwise about ``n = (r_B - r_A) x (r_C - r_A)``, see
  ``gw_dynamics.models.orbits.core``) ``e_z = -n`` on all three spacecraft;
* with ``x = n_lr`` (in S), ``y = e_z x n_lr``, ``z = e_z`` (a right-handed frame, the MOSA
  frame T of a bench aligned on its incident beam, :func:`mosa_frame`):

  - in-plane PAA ``ip = atan2(n_ls . y, n_ls . x)``: the angle from ``n_lr`` to
    ``n_ls,pro`` (the projection of ``n_ls`` onto S), **signed about e_z = z_b**
    (positive: counter-clockwise about z_b, i.e. a positive rotation about z_T);
    ``|ip| = arcsin |n_lr x n_ls,pro / |n_ls,pro||`` is eq 10;
  - out-of-plane PAA ``op = atan2(n_ls . e_z, |n_ls,pro|)``: the angle between ``n_ls`` and
    S, **signed by n_ls . e_z** (positive: the emitted beam tilts towards +z_b = +z_T);
    ``|op| = arcsin |n_ls x n_ls,pro / |n_ls,pro||`` is eq 11;
  - they recombine exactly (right spherical triangle): ``cos PAA = cos ip cos op``, hence
    ``sin^2 PAA = sin^2 ip + sin^2 op - sin^2 ip sin^2 op``.

  The same sign convention holds for bench 1 and bench 2 (both MOSA frames have
  z_T = z_b, ``gw_dynamics.models.geometry``). :func:`inplane_outward` converts to the mirrored,
  per-bench convention (positive away from the other bench's axis) in which the paper's
  "equal magnitude, opposite sign at the two ends of a link" holds for the in-plane angle.

Frames: heliocentric directions and the spacecraft's rest frame
---------------------------------------------------------------
The orbits and light times live in the heliocentric frame (``gw_dynamics.models.orbits.core``; light on
straight lines at c). Read literally in that frame (``frame='inertial'``) the directions
above give ``n_ls - n_lr ~ 2 v_j,perp / c``, with ``v_j`` the remote's *heliocentric*
velocity (~30 km/s): a PAA of up to ~200 µrad that swings over ~397 µrad peak to peak
in-plane over the year, set by the orbital velocity and not by the relative motion.

What the bench sees and the PAAM must correct is the angle in the spacecraft's own rest
frame (momentarily comoving inertial frame, pure boost with axes parallel to the heliocentric
ones: the frame of ``k_from_i`` and of the emitted ``k_emit_i`` in ``gw_dynamics.models.link.core``).
Both photon directions are aberrated by the spacecraft velocity ``v_i``, to first order
``n' = n -+ v_i,perp / c``: the apparent source of the incoming photon shifts *towards*
``v_i`` (``n_lr' = n_lr + v_i,perp / c``) while the rest-frame emission direction of the
outgoing one shifts *away* from it (``n_ls' = n_ls - v_i,perp / c``). The first-order terms do
**not** cancel in the PAA, they add: ``n_ls' - n_lr' ~ 2 (v_j - v_i)_perp / c``, the
relative velocity. So the aberration changes the PAA by ~2 v_i,perp / c, up to ~200 µrad,
i.e. by about 100 times the PAA itself (in-plane: the ~397 µrad p-p annual swing becomes
~30-40 nrad p-p around ~2.0 µrad; out-of-plane: 3.6-3.9 µrad p-p becomes 6.91 µrad p-p;
the heliocentric values also depend on the choice of inertial frame, e.g. heliocentric vs
barycentric, the rest-frame values do not). Terms of second order in v/c (exact Lorentz
aberration vs the first-order formula of ``gw_dynamics.models.link.core``, measured over one year):
< 2.1e-12 rad on the total and in-plane PAA, < 2e-14 rad out-of-plane, since they are common
to the two nearly parallel directions up to O(beta^2 * PAA). Other neglected effects, all
below 1e-12 rad: Shapiro delay (~0.2 us, 600 m/s * 0.2 us / L ~ 4e-14 rad), light bending by
the Sun (~4e-10 rad, common to the reciprocal in/out paths), the non-inertial heliocentric
frame over 10 s.

This module implements both; ``frame='sc'`` (the default, used by ``paa_year``) is the
rest-frame PAA with the *exact* special-relativistic aberration (:func:`aberrate`), the one
whose numbers match the paper's Fig. 5 (in-plane ~1.99 µrad = Omega L / c in magnitude,
out-of-plane 6.90 µrad p-p = 2 sqrt(3) Omega L / c, Omega = 2 pi / yr; the in-plane part is
the rotation of the triangle about its normal at Omega / 2 in inertial space, the
out-of-plane part the in-plane component sqrt(3)/2 Omega of that rotation). The plane S is
built in the same frame as the PAA (the aberrated incident directions for ``'sc'``).

PAAM command (``gw_dynamics.models.geometry.paam_rotation``)
-----------------------------------------------------
``geometry.paam_rotation(in, out) = Rz(in) Ry(-out)`` turns the MOSA axis x_T into
``(cos in cos out, sin in cos out, sin out)`` in the MOSA frame T: ``in`` is the azimuth
about z_T from x_T, ``out`` the elevation towards +z_T. When the bench is aligned on its
incident beam as eqs 12-14 do (x_T = n_lr, z_T = z_b = e_z, the attitude from
``geometry.desired_attitude(n_lr1, n_lr2)``), T is exactly :func:`mosa_frame` and the PAAM
command is the PAA itself, with no small-angle approximation:
``paam_in = ip``, ``paam_out = op`` (:func:`paam_angles`); then
``R_iT @ paam_rotation(ip, op) @ [1, 0, 0] = n_ls``. For a MOSA frame not aligned on the
incident beam use :func:`paam_angles_for_direction`.

Timing (2-core development machine): one year of hourly samples (8767 times) for the six
benches, both light times and the aberration: 0.14 s (the one-year ephemeris: ~0.45 s to
compute, ~0.04 s from its cache).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from gw_dynamics.framework.constants import C_MPS
from gw_dynamics.models import geometry as G
from gw_dynamics.models.orbits.core import light_time_emit, light_time_receive

#: Frames in which the directions are expressed: the spacecraft rest frame (default) or the
#: heliocentric inertial frame of the ephemeris.
FRAMES = ('sc', 'inertial')
#: Bench order of :class:`ConstellationPaa`: (sc, bench) = A1, A2, B1, B2, C1, C2.
BENCHES = tuple((i, b) for i in range(3) for b in (1, 2))


# ----------------------------------------------------------------------------- vectors
def _dot(a, b):
    return np.einsum('...i,...i->...', a, b)


def _norm(a):
    return np.sqrt(_dot(a, a))


def _unit(a):
    return a / _norm(a)[..., None]


def aberrate(k, v_mps):
    """Propagation direction of a photon seen by an observer moving at ``v_mps``.

    ``k`` (..., 3): unit propagation direction in the inertial frame S; ``v_mps`` (..., 3):
    the observer's velocity in S. Returns the unit propagation direction in the observer's
    rest frame S' (pure Lorentz boost, axes parallel to those of S), exact in v/c::

        k' = [k + (gamma^2 / (gamma + 1) (k . beta) - gamma) beta] / [gamma (1 - k . beta)]

    (the standard aberration formula; ``gamma^2 / (gamma + 1) = (gamma - 1) / beta^2`` without
    the 0/0 at rest). First order: ``k' = k - beta + (k . beta) k``.
    """
    k = np.asarray(k, dtype=float)
    beta = np.asarray(v_mps, dtype=float) / C_MPS
    b2 = _dot(beta, beta)
    gamma = 1.0 / np.sqrt(1.0 - b2)
    kb = _dot(k, beta)
    kp = (k + ((gamma * gamma / (gamma + 1.0) * kb - gamma)[..., None]) * beta) / \
        (gamma * (1.0 - kb))[..., None]
    return _unit(kp)        # unit already up to round-off


def to_rest_frame(n_lr, n_ls, v_mps):
    """(n_lr', n_ls') in the rest frame of a bench moving at ``v_mps`` (see module docstring):
    the incoming photon propagates along ``-n_lr``, the outgoing one along ``n_ls``."""
    return -aberrate(-np.asarray(n_lr, dtype=float), v_mps), aberrate(n_ls, v_mps)


# ----------------------------------------------------------------------------- eqs 9-11
def plane_normal(n_lr_bench1, n_lr_bench2):
    """Unit normal of the plane S of the two incident beams, oriented as z_b of eq 12:
    ``e_z = V_S2 x V_S1 / |...|`` with ``V_S1 = n_lr(bench 1)``, ``V_S2 = n_lr(bench 2)``."""
    return _unit(np.cross(n_lr_bench2, n_lr_bench1))


def decompose(n_lr, n_ls, e_z):
    """(paa_rad, inplane_rad, outplane_rad) of eqs 9-11, signed (module docstring).

    ``n_lr``, ``n_ls`` (..., 3) unit vectors, ``e_z`` (..., 3) the unit normal of S. ``n_lr``
    is assumed to lie in S (it does for :func:`plane_normal`); a component along ``e_z`` is
    projected out before the in-plane angle is measured from it.
    """
    n_lr = np.asarray(n_lr, dtype=float)
    n_ls = np.asarray(n_ls, dtype=float)
    e_z = np.asarray(e_z, dtype=float)
    paa = np.arctan2(_norm(np.cross(n_lr, n_ls)), _dot(n_lr, n_ls))
    x = _unit(n_lr - _dot(n_lr, e_z)[..., None] * e_z)
    y = np.cross(e_z, x)
    sx, sy, sz = _dot(n_ls, x), _dot(n_ls, y), _dot(n_ls, e_z)
    ip = np.arctan2(sy, sx)
    op = np.arctan2(sz, np.hypot(sx, sy))
    return paa, ip, op


def inplane_outward(bench: int, inplane_rad):
    """In-plane PAA in the mirrored per-bench convention: positive when ``n_ls`` turns away
    from the other bench's axis (outside the opening angle). Bench 1 sits at +30 deg about
    z_b, bench 2 at -30 deg (``geometry``), so this is ``+ip`` for bench 1, ``-ip`` for
    bench 2. In this convention the two ends of a link (always a bench 1 and a bench 2)
    read equal and opposite in-plane PAAs."""
    if bench not in (1, 2):
        raise ValueError(f'bench must be 1 or 2, got {bench}')
    return np.asarray(inplane_rad) * (1.0 if bench == 1 else -1.0)


# ----------------------------------------------------------------------------- PAAM
def mosa_frame(n_axis, e_z):
    """R_iT (..., 3, 3), columns x_T, y_T, z_T: the MOSA frame of a bench whose optical axis
    is ``n_axis`` (made orthogonal to ``e_z``) in the plane of normal ``e_z`` = z_T = z_b."""
    e_z = _unit(np.asarray(e_z, dtype=float))
    n_axis = np.asarray(n_axis, dtype=float)
    x = _unit(n_axis - _dot(n_axis, e_z)[..., None] * e_z)
    return np.stack([x, np.cross(e_z, x), e_z], axis=-1)


def paam_angles(inplane_rad, outplane_rad):
    """PAAM command (paam_in_rad, paam_out_rad) for ``geometry.paam_rotation`` that turns
    the emitted beam from the incident direction (x_T = n_lr) onto ``n_ls``, the bench
    being aligned on its incident beam with z_T = z_b (module docstring). With the sign
    conventions of :func:`decompose` this is exactly the identity:
    ``paam_in = inplane``, ``paam_out = outplane`` (any size, not a small-angle result)."""
    return np.asarray(inplane_rad, dtype=float), np.asarray(outplane_rad, dtype=float)


def paam_emitted_direction(paam_in_rad, paam_out_rad):
    """Emitted unit direction in the MOSA frame for PAAM angles (vectorised form of
    ``geometry.paam_rotation(in, out) @ [1, 0, 0]``)."""
    a = np.asarray(paam_in_rad, dtype=float)
    e = np.asarray(paam_out_rad, dtype=float)
    return np.stack([np.cos(a) * np.cos(e), np.sin(a) * np.cos(e), np.sin(e)], axis=-1)


def paam_angles_for_direction(n_emit_t):
    """Inverse of :func:`paam_emitted_direction`: the PAAM angles (in, out) that emit along
    ``n_emit_t`` (..., 3, any length), given in MOSA-frame coordinates
    (``R_iT.T @ n_ls`` for an arbitrary MOSA frame R_iT)."""
    v = np.asarray(n_emit_t, dtype=float)
    return np.arctan2(v[..., 1], v[..., 0]), np.arctan2(v[..., 2], np.hypot(v[..., 0], v[..., 1]))


# ----------------------------------------------------------------------------- ephemeris
def _check_frame(frame: str) -> None:
    if frame not in FRAMES:
        raise ValueError(f'frame must be one of {FRAMES}, got {frame!r}')


def beam_directions(eph, sc: int, bench: int, t_s, frame: str = 'sc') -> dict:
    """Directions and light times of one bench at ``t_s`` (scalar or array).

    Returns a dict: ``n_lr``, ``n_ls`` (..., 3) unit vectors in ``frame``; ``light_time_lr_s``
    (incident beam, emitted by the remote at ``t - dt_lr``), ``light_time_ls_s`` (emitted
    beam, received at ``t + dt_ls``), ``arm_m`` (|r_j(t) - r_i(t)|) and ``remote``. The
    ephemeris must cover ``t_s`` +- ~11 s.
    """
    _check_frame(frame)
    j = G.remote_of(sc, bench)
    t = np.asarray(t_s, dtype=float)
    r_i, v_i = eph.state(sc, t)
    dt_lr, t_e = light_time_receive(eph, j, sc, t)
    dt_ls, t_r = light_time_emit(eph, sc, j, t)
    n_lr = _unit(eph.pos(j, t_e) - r_i)
    n_ls = _unit(eph.pos(j, t_r) - r_i)
    if frame == 'sc':
        n_lr, n_ls = to_rest_frame(n_lr, n_ls, v_i)
    return {'remote': j, 'n_lr': n_lr, 'n_ls': n_ls, 'light_time_lr_s': np.asarray(dt_lr),
            'light_time_ls_s': np.asarray(dt_ls), 'arm_m': _norm(eph.pos(j, t) - r_i)}


@dataclass
class ConstellationPaa:
    """PAA of the six benches over the times ``t_s`` (n,); arrays have shape (6, n) in the
    bench order :data:`BENCHES` (A1, A2, B1, B2, C1, C2); vectors (6, n, 3) when kept."""

    t_s: np.ndarray
    frame: str
    paa_rad: np.ndarray
    inplane_rad: np.ndarray
    outplane_rad: np.ndarray
    light_time_lr_s: np.ndarray
    light_time_ls_s: np.ndarray
    arm_m: np.ndarray
    n_lr: np.ndarray | None = None
    n_ls: np.ndarray | None = None
    e_z: np.ndarray | None = None      # (3, n, 3): plane normal per spacecraft
    benches: tuple = field(default=BENCHES)

    @property
    def names(self) -> list[str]:
        return [G.bench_name(i, b) for i, b in self.benches]

    @property
    def remotes(self) -> list[str]:
        return [G.SC_NAMES[G.remote_of(i, b)] for i, b in self.benches]

    def index(self, name: str) -> int:
        """Row of bench ``name`` ('B1')."""
        return self.names.index(name.upper())

    def link_ends(self) -> list[tuple[str, int, int]]:
        """(link name, row of the bench at the first end, row at the other end) per link:
        A-B joins A1 and B2, B-C joins B1 and C2, C-A joins C1 and A2."""
        out = []
        for a, b in G.LINKS:
            ra = self.index(G.bench_name(a, G.bench_towards(a, b)))
            rb = self.index(G.bench_name(b, G.bench_towards(b, a)))
            out.append((G.link_name(a, b), ra, rb))
        return out


def constellation_paa(eph, t_s, frame: str = 'sc', keep_vectors: bool = False) -> ConstellationPaa:
    """PAA, in-plane and out-of-plane components (eqs 9-11) of the six benches at ``t_s``.

    ``t_s`` (n,) TDB s since the epoch; the ephemeris must cover ``[min - 11 s, max + 11 s]``.
    ``frame``: 'sc' (spacecraft rest frame, exact aberration; default) or 'inertial'
    (heliocentric directions). ``keep_vectors`` also returns n_lr, n_ls and the plane
    normals.
    """
    _check_frame(frame)
    t = np.atleast_1d(np.asarray(t_s, dtype=float))
    if t.ndim != 1:
        raise ValueError('t_s must be a scalar or a 1-D array')
    n = t.size
    paa, ip, op, lr, ls, arm = (np.empty((6, n)) for _ in range(6))
    nlr_all = np.empty((6, n, 3)) if keep_vectors else None
    nls_all = np.empty((6, n, 3)) if keep_vectors else None
    ez_all = np.empty((3, n, 3)) if keep_vectors else None
    for i in range(3):
        d = {b: beam_directions(eph, i, b, t, frame) for b in (1, 2)}
        e_z = plane_normal(d[1]['n_lr'], d[2]['n_lr'])
        if keep_vectors:
            ez_all[i] = e_z
        for b in (1, 2):
            row = BENCHES.index((i, b))
            paa[row], ip[row], op[row] = decompose(d[b]['n_lr'], d[b]['n_ls'], e_z)
            lr[row], ls[row], arm[row] = d[b]['light_time_lr_s'], d[b]['light_time_ls_s'], d[b]['arm_m']
            if keep_vectors:
                nlr_all[row], nls_all[row] = d[b]['n_lr'], d[b]['n_ls']
    return ConstellationPaa(t, frame, paa, ip, op, lr, ls, arm, nlr_all, nls_all, ez_all)
