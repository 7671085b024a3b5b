"""Compiled (numba) step of the discrete H-infinity controllers of :mod:`gw_dfacs.hinf`:
``u = sat(C x + D e)``, ``x+ = A x + B e`` with the conditional-integration anti-windup, for
every channel in one call (through numpy a step was ~15 small array operations; tests compare
with the formulas written out in numpy)."""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def step(a, b, c, d, x, e, u_max, i_int):
    """(u, x_next, saturated) for states ``x`` (n, channels) and errors ``e`` (channels,);
    ``u_max`` <= 0: no saturation; ``i_int`` < 0: no integrator to hold."""
    n, ch = x.shape
    u = np.empty(ch)
    x_next = np.empty((n, ch))
    sat = np.zeros(ch, dtype=np.bool_)
    for j in range(ch):
        acc = 0.0
        for i in range(n):
            acc += c[i] * x[i, j]
        u[j] = acc + d * e[j]
        for r in range(n):
            acc = 0.0
            for i in range(n):
                acc += a[r, i] * x[i, j]
            x_next[r, j] = acc + b[r] * e[j]
    if u_max > 0.0:
        for j in range(ch):
            if abs(u[j]) > u_max:
                sat[j] = True
                if i_int >= 0:
                    sgn = 1.0 if u[j] > 0.0 else -1.0
                    # hold the integrator where its increment drives the output further out
                    if c[i_int] * (x_next[i_int, j] - x[i_int, j]) * sgn > 0.0:
                        x_next[i_int, j] = x[i_int, j]
                u[j] = min(max(u[j], -u_max), u_max)
    return u, x_next, sat


def warmup() -> None:
    a = np.eye(2)
    step(a, np.ones(2), np.ones(2), 0.5, np.zeros((2, 3)), np.ones(3), 1.0, 0)
