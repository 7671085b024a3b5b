"""``gw_composed``: every node of a run in one process, on one executor (layout
``composed``). The node list and each node's ROS arguments come from the launcher's spec
file, so the nodes load exactly the parameters they load as separate processes. Per-step
messages between them are handed over in the process (``run.intra_process``, default on;
:class:`gw_dynamics.ros.handover.IntraProcess`)."""
from __future__ import annotations

import argparse
import sys

from gw_dynamics.framework.registry import load_entry
from gw_dynamics.ros.executor_node import run_nodes
from gw_dynamics.ros.step_node import NodeFault
from gw_dynamics.runner.spec import read_spec


def main() -> None:
    ap = argparse.ArgumentParser(prog='gw_composed', description=__doc__)
    ap.add_argument('--spec', required=True, help='launch spec JSON written by gw_run')
    args, _ = ap.parse_known_args()
    specs = read_spec(args.spec)
    def factory(s):
        def make():
            try:
                return load_entry(s.entry)(cli_args=s.ros_args)
            except NodeFault as exc:
                exc.argv = s.ros_args          # where its params (and run.dir) come from
                raise
        return make
    factories = [factory(s) for s in specs]
    sys.exit(run_nodes(factories, args=[sys.argv[0]], intra_process=True))


if __name__ == '__main__':
    main()
