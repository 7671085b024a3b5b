"""Shared helpers for the plant tests: parameters from the package config, a fixed orbit."""
import numpy as np

from gw_dynamics.framework.params import load_node_params
from gw_dynamics.models.plant.core import Plant, PlantParams
from gw_dynamics.runner.spec import config_files


class StillOrbit:
    """An ephemeris stand-in: a fixed heliocentric point (1 au on x)."""
    def state(self, sc, t):
        return np.array([1.495978707e11, 0.0, 0.0]), np.zeros(3)

    def pos(self, sc, t):
        return self.state(sc, t)[0]


def params(overrides=None):
    p = load_node_params(config_files(), '/sc_a/plant', overrides or {})
    return p


def plant_params(**over) -> PlantParams:
    pp = PlantParams.from_params(params())
    for k, v in over.items():
        setattr(pp, k, v)
    return pp


def quiet_params(**over) -> PlantParams:
    """No noise, no SRP, no stiffness, no initial offsets (for invariants)."""
    base = dict(noise=False, srp_area_m2=0.0, stiffness_pos_s2=np.zeros(3),
                stiffness_ang_s2=np.zeros(3), init_att_error_rad=np.zeros(3),
                init_tm_offset_m=np.zeros((2, 3)), init_tm_angle_rad=np.zeros((2, 3)))
    base.update(over)
    return plant_params(**base)


def make(pp, dt=0.1, seed=1):
    pl = Plant(pp, 0, StillOrbit(), seed, dt)
    pl.reset(0.0, np.array([1.0, 0.0, 0.0, 0.0]))
    return pl
