"""Compile (and cache) every numba kernel once: ``python -m gw_dynamics.runner.jit_warmup``
(scripts/bootstrap.sh runs it): the plant's on the package's own parameters, then the
``warmup()`` of every compiled module the installed packages register
(gw_dynamics.framework.registry)."""
from __future__ import annotations

import importlib
import time


def main() -> None:
    from gw_dynamics.framework import registry
    from gw_dynamics.framework.params import load_node_params
    from gw_dynamics.models import geometry as G
    from gw_dynamics.models.plant import jit as pj
    from gw_dynamics.models.plant.core import PlantParams
    from gw_dynamics.runner.spec import config_files
    t0 = time.monotonic()
    pp = PlantParams.from_params(load_node_params(config_files(), '/sc_a/plant'))
    pj.warm(pj.pack_constants(pp, G.MOSA1_ANGLE_RAD, G.MOSA2_NOMINAL_RAD))
    print(f'{pj.__name__} compiled ({time.monotonic() - t0:.1f} s)', flush=True)
    for pkg in registry.packages():
        for name in pkg.jit_modules:
            t1 = time.monotonic()
            mod = importlib.import_module(name)
            if hasattr(mod, 'warmup'):
                mod.warmup()
            print(f'{name} compiled ({time.monotonic() - t1:.1f} s)', flush=True)
    print(f'numeric kernels compiled in {time.monotonic() - t0:.1f} s', flush=True)


if __name__ == '__main__':
    main()
