"""Compiled (numba) geometry of one arriving beam: :meth:`gw_dynamics.models.link.core.LinkDelay.arriving`
without the ~15 small numpy operations per beam (``aberrate`` and ``emitted_axis_inertial``
of :mod:`gw_dynamics.models.link.core` are the reference; tests compare)."""
from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def arrival(r_e, v_e, r_r, v_r, k_emit_i, c_mps):
    """(distance m, offset rad, k_from_i (3,)) of the beam emitted along ``k_emit_i``
    (inertial, emitter's rest frame; any length) from ``r_e`` moving at ``v_e`` and received
    at ``r_r`` moving at ``v_r``."""
    ray = r_r - r_e
    dist = math.sqrt(ray[0] * ray[0] + ray[1] * ray[1] + ray[2] * ray[2])
    n = ray / dist
    kn = math.sqrt(k_emit_i[0] ** 2 + k_emit_i[1] ** 2 + k_emit_i[2] ** 2)
    k = k_emit_i / kn
    # emitted axis in the inertial frame (inverse aberration, first order)
    b = v_e / c_mps
    kb = k[0] * b[0] + k[1] * b[1] + k[2] * b[2]
    m = k + b - kb * k
    axis = m / math.sqrt(m[0] * m[0] + m[1] * m[1] + m[2] * m[2])
    cx = axis[1] * n[2] - axis[2] * n[1]
    cy = axis[2] * n[0] - axis[0] * n[2]
    cz = axis[0] * n[1] - axis[1] * n[0]
    # atan2, not acos: acos(1 - theta^2/2) loses every digit below ~1e-8 rad
    offset = math.atan2(math.sqrt(cx * cx + cy * cy + cz * cz),
                        axis[0] * n[0] + axis[1] * n[1] + axis[2] * n[2])
    # the propagation direction as the moving receiver sees it, reversed
    b = v_r / c_mps
    nb = n[0] * b[0] + n[1] * b[1] + n[2] * b[2]
    m = n - b + nb * n
    k_from = -(m / math.sqrt(m[0] * m[0] + m[1] * m[1] + m[2] * m[2]))
    return dist, offset, k_from


def warmup() -> None:
    z = np.zeros(3)
    arrival(z, z, np.array([1.0, 0.0, 0.0]), z, np.array([1.0, 0.0, 0.0]), 3.0e8)
