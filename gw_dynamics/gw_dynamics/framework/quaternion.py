"""Quaternion algebra (Hamilton convention, scalar first: q = [w, x, y, z]).

``q_xy`` is the orientation of frame x relative to frame y; as an operator it maps
x-coordinates to y-coordinates, ``v_y = q_xy (x) [0, v_x] (x) q_xy*`` (the reference paper's
eq. 4/19 convention: ``dq/dt = 1/2 q (x) [0, omega]`` with omega in the body frame). The
rotation matrix ``dcm(q_xy)`` is ``R_yx`` (``v_y = R_yx v_x``). Messages carry
geometry_msgs/Quaternion (x, y, z, w); :func:`from_xyzw` / :func:`to_xyzw` convert.
"""
from __future__ import annotations

import math

import numpy as np

IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])


class QuaternionError(ValueError):
    """A quaternion is not finite or not of unit norm."""


def _floats(a):
    """The components of a small vector as Python floats when it is an ndarray: scalar
    arithmetic on them is the same IEEE arithmetic as on numpy scalars, several times
    cheaper (these helpers run hundreds of times a step)."""
    return a.tolist() if type(a) is np.ndarray else a


def mul(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton product p (x) q."""
    pw, px, py, pz = _floats(p)
    qw, qx, qy, qz = _floats(q)
    return np.array([
        pw * qw - px * qx - py * qy - pz * qz,
        pw * qx + px * qw + py * qz - pz * qy,
        pw * qy - px * qz + py * qw + pz * qx,
        pw * qz + px * qy - py * qx + pz * qw,
    ])


def conj(q: np.ndarray) -> np.ndarray:
    w, x, y, z = _floats(q)
    return np.array([w, -x, -y, -z])


def normalize(q: np.ndarray) -> np.ndarray:
    w, x, y, z = _floats(q)
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not n > 0.0 or not math.isfinite(n):
        raise QuaternionError(f'cannot normalise quaternion {q}')
    return np.asarray(q, dtype=float) / n


def positive(q: np.ndarray) -> np.ndarray:
    """The representative with w >= 0 (q and -q are the same rotation)."""
    return -q if q[0] < 0 else q


def check_unit(q, tol: float = 1e-6, what: str = 'quaternion') -> np.ndarray:
    """Validate a measured quaternion: finite and |q| within ``tol`` of 1; returns it as
    float array. Raises :class:`QuaternionError` with the reason."""
    q = np.asarray(q, dtype=float)
    if q.shape != (4,):
        raise QuaternionError(f'{what} must have 4 elements, got shape {q.shape}')
    w, x, y, z = q.tolist()
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not abs(n - 1.0) <= tol:                    # also NaN and inf
        if not all(math.isfinite(c) for c in (w, x, y, z)):
            raise QuaternionError(f'{what} is not finite: {q.tolist()}')
        raise QuaternionError(f'{what} is not unit: |q| = {n:.9f}')
    return q


def rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """q (x) v (x) q* : maps coordinates in the rotated frame to the reference frame."""
    return dcm(q) @ v


def dcm(q: np.ndarray) -> np.ndarray:
    """Rotation matrix R with v_ref = R v_rot for q = q_rot,ref."""
    w, x, y, z = _floats(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def from_dcm(r: np.ndarray) -> np.ndarray:
    """Inverse of :func:`dcm` (Shepperd's method), w >= 0."""
    tr = r[0, 0] + r[1, 1] + r[2, 2]
    cand = np.array([tr, r[0, 0], r[1, 1], r[2, 2]])
    i = int(np.argmax(cand))
    if i == 0:
        w = 0.5 * math.sqrt(1 + tr)
        q = [w, (r[2, 1] - r[1, 2]) / (4 * w), (r[0, 2] - r[2, 0]) / (4 * w), (r[1, 0] - r[0, 1]) / (4 * w)]
    elif i == 1:
        x = 0.5 * math.sqrt(1 + 2 * r[0, 0] - tr)
        q = [(r[2, 1] - r[1, 2]) / (4 * x), x, (r[0, 1] + r[1, 0]) / (4 * x), (r[0, 2] + r[2, 0]) / (4 * x)]
    elif i == 2:
        y = 0.5 * math.sqrt(1 + 2 * r[1, 1] - tr)
        q = [(r[0, 2] - r[2, 0]) / (4 * y), (r[0, 1] + r[1, 0]) / (4 * y), y, (r[1, 2] + r[2, 1]) / (4 * y)]
    else:
        z = 0.5 * math.sqrt(1 + 2 * r[2, 2] - tr)
        q = [(r[1, 0] - r[0, 1]) / (4 * z), (r[0, 2] + r[2, 0]) / (4 * z), (r[1, 2] + r[2, 1]) / (4 * z), z]
    return positive(normalize(np.array(q)))


def from_rotvec(phi: np.ndarray) -> np.ndarray:
    """Quaternion of a rotation by |phi| about phi/|phi|."""
    p0, p1, p2 = _floats(phi)
    a = math.sqrt(p0 * p0 + p1 * p1 + p2 * p2)
    if a < 1e-8:
        # series to keep full precision for the tiny angles of this project
        s = 0.5 - a * a / 48.0
        return normalize(np.array([1.0 - a * a / 8.0, s * p0, s * p1, s * p2]))
    s = math.sin(0.5 * a) / a
    return np.array([math.cos(0.5 * a), s * p0, s * p1, s * p2])


def to_rotvec(q: np.ndarray) -> np.ndarray:
    """Rotation vector of q (angle in [0, pi])."""
    q = positive(q)
    v = np.asarray(q[1:], dtype=float)
    s = math.sqrt(v @ v)
    if s < 1e-300:
        return 2.0 * v
    return 2.0 * math.atan2(s, q[0]) / s * v


def angle_between(p: np.ndarray, q: np.ndarray) -> float:
    """Rotation angle of p* (x) q in [0, pi]."""
    d = abs(float(np.dot(p, q)))
    return 2.0 * math.acos(min(1.0, d))


def axis_angle_z(a: float) -> np.ndarray:
    return np.array([math.cos(0.5 * a), 0.0, 0.0, math.sin(0.5 * a)])


def omega_matrix(w: np.ndarray) -> np.ndarray:
    """4x4 matrix with dq/dt = 1/2 Omega(w) q for q (x) [0, w] (w in the rotated frame)."""
    wx, wy, wz = w
    return np.array([[0.0, -wx, -wy, -wz],
                     [wx, 0.0, wz, -wy],
                     [wy, -wz, 0.0, wx],
                     [wz, wy, -wx, 0.0]])


def propagate(q: np.ndarray, w: np.ndarray, dt: float) -> np.ndarray:
    """Exact propagation for a constant body rate over dt: q (x) exp(w dt / 2)."""
    return mul(q, from_rotvec(np.asarray(w) * dt))


def euler_xyz(q: np.ndarray) -> np.ndarray:
    """Roll-pitch-yaw angles (x, y, z; R = Rz(psi) Ry(theta) Rx(phi)) of q, for plots."""
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.array([roll, pitch, yaw])


def from_xyzw(x, y, z, w) -> np.ndarray:
    return np.array([w, x, y, z], dtype=float)


def to_xyzw(q: np.ndarray) -> tuple[float, float, float, float]:
    return float(q[1]), float(q[2]), float(q[3]), float(q[0])


def cross3(a, b) -> np.ndarray:
    """Cross product of two 3-vectors (~10x faster than np.cross for single vectors)."""
    a0, a1, a2 = _floats(a)
    b0, b1, b2 = _floats(b)
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def norm3(a) -> float:
    a0, a1, a2 = _floats(a)
    return math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)


def skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
