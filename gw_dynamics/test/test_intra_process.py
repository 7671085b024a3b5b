"""The composed layout's in-process hand-over (gw_dynamics.ros.handover.IntraProcess): FIFO order, no nested
deliveries however long the chain, batches handed back to the executor."""
from gw_dynamics.ros.handover import IntraProcess


class FakeExecutor:
    def __init__(self):
        self.tasks = []

    def create_task(self, fn):
        self.tasks.append(fn)


class Relay:
    """An input whose node publishes onward what it receives (a chain of steps)."""

    def __init__(self, name, router, log, depth, forward=None, hops=0):
        self.name, self.router, self.log, self.depth = name, router, log, depth
        self.forward, self.hops = forward, hops

    def accept(self, stamp, data):
        self.depth[0] += 1
        self.depth[1] = max(self.depth[1], self.depth[0])
        self.log.append((self.name, data))
        if self.forward is not None and data[1] < self.hops:
            self.router.deliver(self.forward, stamp, (data[0], data[1] + 1))
        self.depth[0] -= 1


def test_chain_is_delivered_in_order_without_nesting_in_batches():
    """One message starts a chain of 300 steps (each delivery publishes the next, as plant ->
    sensors -> ... -> plant do): it runs one batch per executor event, never nested."""
    r = IntraProcess()
    ex = FakeExecutor()
    r.executor = ex
    log, depth = [], [0, 0]
    b = Relay('b', r, log, depth)
    a = Relay('a', r, log, depth, hops=300)
    a.forward = [a, b]                        # onward to itself and to a second subscriber
    r.deliver([a], 0, (0, 0))
    assert len(log) == IntraProcess.BATCH and len(ex.tasks) == 1
    n_events = 1
    while ex.tasks:
        ex.tasks.pop(0)()
        n_events += 1
    assert depth[1] == 1                      # never a delivery inside a delivery
    assert [x for x in log if x[0] == 'a'] == [('a', (0, i)) for i in range(301)]
    assert [x for x in log if x[0] == 'b'] == [('b', (0, i)) for i in range(1, 301)]
    assert n_events == -(-len(log) // IntraProcess.BATCH) and not r.queue


def test_fan_out_reaches_every_local_subscriber():
    r = IntraProcess()
    r.executor = FakeExecutor()
    log, depth = [], [0, 0]
    subs = [Relay(n, r, log, depth) for n in 'xyz']
    r.deliver(subs, 0, (7, 0))
    assert log == [('x', (7, 0)), ('y', (7, 0)), ('z', (7, 0))]
