"""The design specification of the H-infinity loops: the plants as the on-board database
knows them (Physics) and each loop's requirements and weights (LoopSpec). Rationale:
:mod:`gw_dfacs.design.synthesis`."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gw_dynamics.framework.params import get_float, get_int, get_vector, load_node_params

NODE_FQN = '/sc_a/dfacs'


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
