"""What the numeric kernel makes of a run, in the form a bag holds it (for tests that compare
a recorded run with the middleware-free loop)."""
from __future__ import annotations


def kernel_payloads(scenario: str, duration_s: float, seed: int, spacecraft=None,
                    n_steps: int | None = None, overrides=None) -> dict[str, list[bytes]]:
    """topic -> the CDR bytes of every record the kernel's modules publish, in order, as
    ``Bag.payloads()`` returns a recorded bag's (``spacecraft``: the scenario's by default;
    ``overrides``: more flat parameters, e.g. a faults file's)."""
    from gw_dynamics.bag.codec import codec_for
    from gw_dynamics.runner.kernel import Kernel
    from gw_dynamics.runner.spec import config_files, scenario_file
    k = Kernel(config_files() + [scenario_file(scenario)],
               {**(overrides or {}), 'sim.duration_s': duration_s, 'sim.seed': seed}, spacecraft)
    got: dict[str, list[bytes]] = {}

    def record(topic, t_ns, arr, typ):
        fid = 'J2000' if typ.endswith(('SpacecraftTruth', 'SensorFrame', 'NavSolution',
                                       'ArrivingBeams')) else ''
        got.setdefault(topic, []).append(codec_for(typ).encode(t_ns, arr, fid))
    k.run_loop(n_steps, record=record)
    return got
