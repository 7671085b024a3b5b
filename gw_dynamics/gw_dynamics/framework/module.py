"""Flight-software and simulation modules (no middleware): the unit both the ROS 2 nodes and
the middleware-free kernel run.

A module is Basilisk's pattern: built from the nested parameters, seeded at construction
from (run seed, spacecraft, stream), and stepped: ``step(k, inputs) -> outputs``. Inputs and
outputs are message *records* (numpy structured records of the gw_msgs layouts, see
:mod:`gw_dynamics.bag.codec`) keyed by port name, so a module speaks the message contract
without any middleware: the node (``gw_dynamics.ros.module_node.ModuleNode``) decodes what
arrives and publishes what the module returns; the kernel (:mod:`gw_dynamics.runner.kernel`) hands
records from one module to the next. Every output record carries its ``step``; it is
stamped with that step's simulated time.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gw_dynamics.bag.codec import codec_for
from gw_dynamics.framework import params as P, quaternion as Q
from gw_dynamics.framework.simtime import StepClock


@dataclass(frozen=True)
class Port:
    name: str            # key in the step() dictionaries
    topic: str           # ROS topic, relative to the spacecraft namespace unless absolute
    type: str            # 'gw_msgs/SpacecraftTruth'
    offset: int = 0      # inputs: step k needs the message of step k + offset (none if < 0)
    frame_id: str = ''   # outputs: header frame
    event: bool = False  # outputs: published on events only (transient local, no subscriber needed)
    required: bool = True  # outputs: the node reports READY only once something subscribes


class RunInfo:
    """Run-wide parameters every module and node reads (``sim.*`` and ``run.*``)."""

    def __init__(self, p: dict[str, Any]):
        step_ns = P.get_int(p, 'sim.step_ns', min=1)
        duration_s = P.get_float(p, 'sim.duration_s', positive=True)
        self.clock = StepClock.from_duration(step_ns, duration_s)
        self.seed = P.get_int(p, 'sim.seed', 0, min=0)
        d = P.get_str(p, 'run.dir', '')
        self.run_dir = Path(d) if d else None
        # the run's identity (scripts/run.sh and replay.sh draw one per run): a node that sees
        # a node of another run on its ROS domain stops, naming it, rather than mix their data
        self.run_id = P.get_str(p, 'run.id', '')
        self.record = P.get_bool(p, 'run.record', self.run_dir is not None)
        self.watchdog_s = P.get_float(p, 'run.watchdog_timeout_s', 10.0, positive=True)
        self.startup_s = P.get_float(p, 'run.startup_timeout_s', 120.0, positive=True)
        self.realtime = P.get_bool(p, 'run.realtime', False)
        # benchmark mode (scripts/bench.sh --null): every module answers each step with
        # default records, so a run measures the middleware, lockstep and recording alone
        self.null_modules = P.get_bool(p, 'run.null_modules', False)
        # composed layout: per-step messages between the process's nodes handed over in it
        self.intra_process = P.get_bool(p, 'run.intra_process', True)
        self.start_gate = [g for g in P.get_str_list(p, 'run.start_gate', ['']) if g]
        # flight nodes: a checkpoint of the module every checkpoint_s of simulated time (0:
        # none; a restarted node then rebuilds from step 0); the supervisor restarts a killed
        # flight process with restart_generation 1, 2, ... (framework.checkpoint)
        self.checkpoint_s = P.get_float(p, 'run.checkpoint_s', 10.0, min=0.0)
        self.checkpoint_steps = int(round(self.checkpoint_s / self.clock.dt_s)) \
            if self.checkpoint_s > 0 else 0
        self.generation = P.get_int(p, 'run.restart_generation', 0, min=0)
        self.restart = P.get_bool(p, 'run.restart', True)
        self.restart_window_s = P.get_float(p, 'run.restart_window_s', 60.0, min=0.0)


class Module:
    """Base class: subclasses set ROLE, INPUTS, OUTPUTS and implement :meth:`step`.

    Two kinds of module share this contract. A *lockstep* module (``LOCKSTEP = True``: plant,
    sensors, navigation, DFACS) is stepped once per step k with every input of step k
    (``inputs[port] = record``, or None for an offset input before the run's start). A
    *streaming* module (``LOCKSTEP = False``: the link delay) is stepped with whatever inputs
    have arrived for step k, one port or several (``step(k, {'truth_a': rec})``), and returns
    every output it can now compute, of any step (each record names its step); it tells how
    far it got through :meth:`finished`, :meth:`watermark_step` and :meth:`waiting_for`."""

    ROLE = 'module'
    TIME_MASTER = False
    LOCKSTEP = True
    INPUTS: tuple[Port, ...] = ()
    OUTPUTS: tuple[Port, ...] = ()
    # the parameter section of the orbits the module propagates ('orbit': the truth;
    # 'onboard.orbit': the flight software's ground ephemeris), or None: a runner hosting
    # several modules builds one ephemeris per distinct configuration and hands it to each
    # (keyword ``ephemeris``)
    EPHEMERIS: str | None = None

    def __init__(self, params: dict, sc: int | None, run: RunInfo):
        self.params = params
        self.sc = sc
        self.run = run
        self.clock = run.clock
        self.dt = run.clock.dt_s
        self._codecs = {o.name: codec_for(o.type) for o in self.OUTPUTS}
        self._frames = {o.name: o.frame_id for o in self.OUTPUTS}
        self._packers: dict[str, tuple] = {}
        self.log: list[str] = []          # human-readable events (rejections...) for the node
        self.counters: dict[str, int] = {}

    def reset(self, run: RunInfo) -> None:
        """Put the module in its state at the start of ``run``: the initial state, every
        random stream drawn anew from (run seed, spacecraft, stream), the dispersions drawn
        from the run seed, the counters cleared. A constructor ends by calling it; calling it
        again restarts the module, and the same run and inputs then give the same outputs
        (Basilisk's Reset). ``run`` may change the seed, not the clock: what the constructor
        sized from the run's span (the ephemeris) stays. Subclasses extend it
        (``super().reset(run)`` first)."""
        self.run = run
        self.clock = run.clock
        self.dt = run.clock.dt_s
        self.log = []
        self.counters = {}

    def new(self, name: str, strings: dict | None = None):
        """A fresh record array (1,) for output ``name`` (with the given string fields);
        fill ``arr[0][field]``."""
        return self._codecs[name].template(self._frames[name], strings)

    def __getstate__(self):
        # a checkpoint holds the module's state, not its caches: record()'s packers hold
        # dtypes the codecs of the process that made them know, and a restarted life's
        # codecs (new ones, codec_for's) learn their layouts only when it makes templates
        state = self.__dict__.copy()
        state['_packers'] = {}
        return state

    def record(self, name: str, values: dict):
        """A fresh record array (1,) for output ``name`` holding ``values`` (top-level field
        -> value; a nested message as a tuple in its definition's field order, e.g. a
        geometry_msgs/Quaternion as (x, y, z, w)) and the definition's defaults elsewhere,
        written with one assignment: several times cheaper than field-by-field writes."""
        packer = self._packers.get(name)
        if packer is None:
            tpl = self.new(name)
            # field -> default (in the dtype's order), and the template's dtype and bytes
            # (what new() copies: zeroed padding, the defaults, the frame id)
            packer = self._packers[name] = (dict(zip(tpl.dtype.names, tpl[0].item())),
                                            tpl.dtype, tpl.tobytes())
        defaults, dtype, raw = packer
        filled = defaults.copy()
        filled.update(values)               # existing keys keep their (the dtype's) order
        if len(filled) != len(defaults):
            raise KeyError(f'{self._codecs[name].type} has no fields '
                           f'{sorted(set(values) - set(defaults))}')
        arr = np.frombuffer(bytearray(raw), dtype=dtype)
        arr[0] = tuple(filled.values())
        return arr

    def note(self, counter: str, message: str) -> None:
        """Record an event (a rejected input, a saturation...): counted, and logged by nodes."""
        self.counters[counter] = self.counters.get(counter, 0) + 1
        self.log.append(message)

    def prepare(self) -> None:
        """Load what the first step would otherwise load (compiled kernels from the cache,
        lazily imported models), so that it is not paid inside the stepping loop. Called once,
        before the run starts (the node before it reports READY); changes nothing the steps
        compute (no state, no random stream)."""

    def begin(self) -> dict:
        """Time masters: the outputs that open step 0."""
        return {}

    def step(self, k: int, inputs: dict) -> dict:
        """Outputs of step k: port name -> record array, or a list of them (events; a
        streaming module's outputs of several steps)."""
        raise NotImplementedError

    def inputs(self) -> tuple[Port, ...]:
        """The input ports this instance uses (all of INPUTS unless it says otherwise)."""
        return self.INPUTS

    def outputs(self) -> tuple[Port, ...]:
        """The output ports this instance uses."""
        return self.OUTPUTS

    def stamp_ns(self, port: str, arr) -> int:
        """The header stamp of an output record: its step's time."""
        return self.clock.t_ns(int(arr[0]['step']))

    # streaming modules (LOCKSTEP = False) only
    def finished(self) -> bool:
        """Every output of every step produced."""
        raise NotImplementedError

    def watermark_step(self) -> int:
        """No later output will be of a step before this one."""
        raise NotImplementedError

    def waiting_for(self) -> list[tuple[str, int]]:
        """(input port, step) the next outputs wait for (for the watchdog)."""
        raise NotImplementedError


def null_step(module: Module, k: int) -> dict:
    """The benchmark mode's step (``run.null_modules``, scripts/bench.sh --null) of any
    module: its per-step outputs with their definitions' default values, stamped with the
    step they belong to (a time master's step k opens step k + 1), no numeric work. A hook
    of the benchmark, not part of the module contract."""
    s = k + 1 if module.TIME_MASTER else k
    out = {}
    if s < module.clock.n_steps:
        for port in module.outputs():
            if not port.event:
                out[port.name] = arr = module.new(port.name)
                arr[0]['step'] = s
    return out


def quat(rec):
    """geometry_msgs/Quaternion record (x, y, z, w) -> [w, x, y, z]."""
    return Q.from_xyzw(rec['x'], rec['y'], rec['z'], rec['w'])


def set_quat(rec, q) -> None:
    """[w, x, y, z] -> a geometry_msgs/Quaternion record."""
    rec['x'], rec['y'], rec['z'], rec['w'] = Q.to_xyzw(q)


def set_stamp(header_rec, t_ns: int) -> None:
    header_rec['stamp'] = divmod(int(t_ns), 1_000_000_000)
