"""Plant module: the spacecraft's truth dynamics (gw_dynamics.models.plant.core) and the time master of
its spacecraft.

Step k: ``begin`` returns the truth of step 0; ``step(k, {'cmd': command of step k})``
applies the command over [t_k, t_k+1) and returns the truth of step k+1 (nothing after the
last step). The truth carries the beams both benches emit. A command with a non-finite or
out-of-range value (thrusters outside 1-100 uN, GRS, MOSA2 or PAAM beyond their authority)
is rejected whole with a logged reason and the last valid command is held instead (before
the first valid one: thrusters on their balanced bias, everything else idle); the state is
never touched by it.

The plant's parameters are the truth's with the run's dispersions drawn for its spacecraft
(gw_dynamics.framework.dispersions; ``dispersed`` holds the draws). The thruster and PAAM
faults of the run's schedule (gw_dynamics.framework.faults) strike over the steps they are
active.
"""
from __future__ import annotations

import numpy as np

from gw_dynamics.framework import dispersions, faults, quaternion as Q
from gw_dynamics.framework.constants import SPACECRAFT
from gw_dynamics.framework.module import Module, Port
from gw_dynamics.models import geometry as G
from gw_dynamics.models.orbits.core import ephemeris_for
from gw_dynamics.models.plant.core import Command, CommandError, Plant, PlantParams


class PlantModule(Module):
    ROLE = 'plant'
    TIME_MASTER = True
    INPUTS = (Port('cmd', 'dfacs/cmd', 'gw_msgs/ActuatorCommand'),)
    OUTPUTS = (Port('truth', 'plant/truth', 'gw_msgs/SpacecraftTruth', frame_id='J2000'),)
    EPHEMERIS = 'orbit'

    def __init__(self, params, sc, run, ephemeris=None):
        super().__init__(params, sc, run)
        self.nominal = params       # the truth's nominal values; reset draws the dispersions
        self.eph = ephemeris if ephemeris is not None else ephemeris_for(params, run.clock)
        self._check_layout()
        sched = faults.schedule(params, SPACECRAFT[sc])
        self._thr_faults = faults.Injector(sched, 'thruster')
        self._paam_faults = faults.Injector(sched, 'paam')
        self.reset(run)

    def reset(self, run) -> None:
        super().reset(run)
        # the truth of this spacecraft: its parameters with the run's dispersions drawn
        self.params, self.dispersed = dispersions.apply(self.nominal, run.seed, self.sc)
        # and its orbit's departure from the design (drawn, as the ephemeris applies it)
        self.dispersed = {**self.dispersed,
                          **dispersions.draw(self.nominal, run.seed, self.sc, orbit=True)}
        self.pp = PlantParams.from_params(self.params)
        self.plant = Plant(self.pp, self.sc, self.eph, run.seed, self.dt)
        bias = 0.5 * (self.pp.thr_min_n + self.pp.thr_max_n)
        self.last_cmd = Command(thrust_n=np.full(len(self.pp.thr_dir_b), bias))
        self._r_now = None          # the plant's position at the current step (from _truth)

    def prepare(self) -> None:
        from gw_dynamics.models.plant import jit as plant_jit
        plant_jit.warm(self.plant._cp)

    def _nominal(self, t_s):
        r = [self.eph.pos(i, t_s) for i in range(3)]
        return G.desired_attitude(r[G.remote_of(self.sc, 1)] - r[self.sc],
                                  r[G.remote_of(self.sc, 2)] - r[self.sc])

    def begin(self) -> dict:
        # start on the nominal pointing attitude (plus the configured error), turning with it
        q0, a0 = self._nominal(0.0)
        q1, a1 = self._nominal(1.0)
        self.plant.reset(0.0, q0)
        self.plant.x2[15:18] += Q.to_rotvec(Q.mul(Q.conj(q0), q1))
        self.plant.x1[19] += a0                  # configured offset from the nominal angle
        self.plant.x2[18] += a1 - a0
        return {'truth': self._truth(0)}

    def step(self, k: int, inputs: dict) -> dict:
        cmd = self._command(k, inputs['cmd'])
        if self._thr_faults.faults:
            self.plant.thruster_faults = self._thr_faults.active(self.clock.t_ns(k))
        if self._paam_faults.faults:
            self.plant.paam_faults = self._paam_faults.active(self.clock.t_ns(k))
        self.plant.step(cmd, r_i=self._r_now)       # the position the truth of step k has
        if k + 1 >= self.clock.n_steps:
            return {}
        return {'truth': self._truth(k + 1)}

    def _command(self, k, rec) -> Command:
        try:
            cmd = Command.from_record(rec)
            self.plant.check_command(cmd)
        except CommandError as exc:
            self.note('rejected_commands', f'step {k}: rejected actuator command ({exc}); '
                      'holding the last valid command')
            return self.last_cmd
        self.last_cmd = cmd
        return cmd

    # gw_msgs/EmittedBeam's fields in definition order (_truth writes each bench's as a tuple;
    # Module.record takes the top-level fields by name)
    BEAM_FIELDS = ('r_i_m', 'v_i_mps', 'k_i', 'power_w', 'sc', 'bench', 'laser_on')

    def _check_layout(self) -> None:
        names = self.new('truth').dtype['bench_out'].base.names
        if names != self.BEAM_FIELDS:
            raise TypeError(f'gw_msgs/EmittedBeam changed: update PlantModule.BEAM_FIELDS '
                            f'(now {names})')

    def _truth(self, k: int):
        p = self.plant
        r_i, v_i = p.position()
        self._r_now = r_i
        w, x, y, z = p.q_bi.tolist()
        tm = [p.tm_state(0), p.tm_state(1)]
        last = p.last
        beams = [(r_i, v_i, k_i, power, self.sc, b + 1, on)
                 for b, (on, k_i, power) in enumerate(p.emissions())]
        return self.record('truth', {
            'step': k, 'r_i_m': r_i, 'v_i_mps': v_i, 'q_bi': (x, y, z, w),
            'omega_b_radps': p.omega_b, 'alpha_mosa2_rad': p.alpha,
            'omega_mosa2_radps': p.omega_alpha, 'tm': tm, **last, 'paam_rad': p.paam,
            'laser_on': p.laser_on, 'bench_out': beams})
