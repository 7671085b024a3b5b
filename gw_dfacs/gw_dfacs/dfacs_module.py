"""DFACS module of one spacecraft: step k needs the navigation solution of step k and
returns the actuator command of step k (applied by the plant over [t_k, t_k+1)).

The SC attitude and MOSA2 commands are the feedback law's (H-infinity or PID) plus, with
``dfacs.feedforward``, the torques that make the SC and MOSA2 follow the desired trajectory
(J domega_ref + omega_ref x J omega_ref, and the MOSA2 pivot inertia times its angular
acceleration, whose reaction the SC torque also carries).

Loops (gw_dfacs.controllers): SC attitude and MOSA2 pointing, drag-free on TM1 (thrusters),
suspension of TM2 and of both TMs' attitude (GRS); the thruster wrench goes through the
allocation (gw_dfacs.allocation) to 12 thrust commands within range and resolution, re-solved
on the others when navigation's FDIR has isolated thrusters (they are switched off). The PAAM
angles and laser switches requested by navigation and guidance are forwarded.
"""
from __future__ import annotations

import numpy as np

from gw_dynamics.framework import quaternion as Q
from gw_dynamics.framework.module import Module, Port
from gw_dynamics.framework.params import get_bool, get_float
from gw_dynamics.models import geometry as G

from gw_dfacs.allocation import ThrusterAllocator
from gw_dfacs.controllers import Dfacs, LoopConfig


_ZERO3 = np.zeros(3)
_ZERO3.flags.writeable = False


class DfacsModule(Module):
    ROLE = 'dfacs'
    INPUTS = (Port('nav', 'navigation/solution', 'gw_msgs/NavSolution'),)
    OUTPUTS = (Port('cmd', 'dfacs/cmd', 'gw_msgs/ActuatorCommand'),)

    def __init__(self, params, sc, run):
        super().__init__(params, sc, run)
        self.loop_config = LoopConfig.from_params(params)
        self.alloc = ThrusterAllocator.from_params(params)
        self.r_t1 = G.r_b_t(1)
        # actuator authority (on-board database): commands are saturated here, never sent
        # out of range
        self.f_grs_max_n = get_float(params, 'onboard.spacecraft.grs.force_max_n', positive=True)
        self.t_grs_max_nm = get_float(params, 'onboard.spacecraft.grs.torque_max_nm', positive=True)
        self.t_mosa2_max_nm = get_float(params, 'onboard.spacecraft.mosa2.torque_max_nm',
                                        positive=True)
        self.paam_max = get_float(params, 'onboard.payload.paam_range_rad', positive=True)
        self.feedforward = get_bool(params, 'dfacs.feedforward')
        self.reset(run)

    def reset(self, run) -> None:
        super().reset(run)
        self.loops = Dfacs(self.loop_config, self.params, self.dt)   # the controllers' states
        self.j_pivot = self.loops.j_pivot

    def step(self, k: int, inputs: dict) -> dict:
        nav = inputs['nav']
        L = self.loops
        force_b = _ZERO3
        torque_b = _ZERO3
        t_mosa2_nm = 0.0
        f_tm2_n = t_tm1_nm = t_tm2_nm = _ZERO3
        if nav['valid']:
            w_ref = np.asarray(nav['omega_b_ref_radps'])
            rate_err = np.asarray(nav['omega_b_est_radps']) - w_ref
            torque_b = L.att(nav['att_err_rad'], rate_err)
            if L.law == 'hinf' and L.att.saturated.any():
                self.counters['saturated_attitude_law'] = \
                    self.counters.get('saturated_attitude_law', 0) + 1
            t_mosa2_nm = float(L.mosa([nav['alpha_mosa2_err_rad']],
                                  [nav['omega_mosa2_est_radps'] - nav['omega_mosa2_ref_radps']])[0])
            if self.feedforward:
                # the torques that make the SC and MOSA2 follow the desired trajectory: the
                # loops then only correct what the model misses
                dw = np.asarray(nav['domega_b_ref_radps2'])
                a_mosa = self.j_pivot * (dw[2] + float(nav['domega_mosa2_ref_radps2']))
                torque_b = torque_b + L.inertia * dw + Q.cross3(w_ref, L.inertia * w_ref)
                torque_b[2] += a_mosa
                t_mosa2_nm += a_mosa
            t_mosa2_nm = self._sat('mosa2', t_mosa2_nm, self.t_mosa2_max_nm)
            tm1, tm2 = nav['tm_est'][0], nav['tm_est'][1]
            # drag-free: the SC follows TM1 (a TM displaced +x in its housing asks for +x force)
            force_b = -(self.r_t1 @ L.dragfree(tm1['r_h_m'], tm1['v_h_mps']))
            f_tm2_n = self._sat('grs_force', L.susp(tm2['r_h_m'], tm2['v_h_mps']), self.f_grs_max_n)
            t = L.tm_att(np.concatenate([tm1['phi_h_rad'], tm2['phi_h_rad']]),
                         np.concatenate([tm1['omega_h_radps'], tm2['omega_h_radps']]))
            t = self._sat('grs_torque', t, self.t_grs_max_nm)
            t_tm1_nm, t_tm2_nm = t[:3], t[3:]
        iso = nav['thruster_isolated']
        a = self.alloc.allocate(force_b, torque_b, iso, nav['thruster_out_n'])
        if a.scale < 1.0:
            self.counters['saturated_thrusters'] = self.counters.get('saturated_thrusters', 0) + 1
        paam = self._sat('paam', np.asarray(nav['paam_cmd_rad']), self.paam_max)
        # TM1's force is not commanded (f_tm1_n stays zero): drag-free moves the SC around it
        return {'cmd': self.record('cmd', {
            'step': k, 't_tm1_nm': t_tm1_nm, 'f_tm2_n': f_tm2_n, 't_tm2_nm': t_tm2_nm,
            'thrust_n': a.thrust_n, 'f_thr_b_n': a.wrench[:3], 't_thr_b_nm': a.wrench[3:],
            't_mosa2_nm': t_mosa2_nm, 'paam_rad': paam, 'laser_on': nav['laser_cmd']})}

    def _sat(self, name, u, limit):
        """Clip to the actuator's authority, counting saturated steps."""
        if isinstance(u, float):
            if abs(u) > limit:
                self.counters[f'saturated_{name}'] = self.counters.get(f'saturated_{name}', 0) + 1
                return max(-limit, min(limit, u))
            return u
        u = np.asarray(u, dtype=float)
        if (np.abs(u) > limit).any():
            self.counters[f'saturated_{name}'] = self.counters.get(f'saturated_{name}', 0) + 1
            u = np.minimum(np.maximum(u, -limit), limit)
        return u if u.ndim else float(u)
