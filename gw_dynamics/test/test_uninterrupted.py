"""SIGINT between publishing a message and recording it (gw_dynamics.ros.ports_node.UNINTERRUPTED): the
interrupt waits for the end of the block, so both happen or neither; outside any block it
interrupts at once, as Python's default handler does."""
import os
import signal

import pytest

from gw_dynamics.ros import ports_node as L


@pytest.fixture
def handler():
    old = signal.signal(signal.SIGINT, L.on_sigint)
    yield
    signal.signal(signal.SIGINT, old)
    L.UNINTERRUPTED.__init__()


def test_a_sigint_inside_the_block_waits_for_its_end(handler):
    done = []
    with pytest.raises(KeyboardInterrupt):
        with L.UNINTERRUPTED:
            done.append('published')
            os.kill(os.getpid(), signal.SIGINT)        # the handler runs here, in this thread
            done.append('recorded')
            with L.UNINTERRUPTED:                       # nested: still deferred to the outer end
                done.append('inner')
            done.append('counted')
    assert done == ['published', 'recorded', 'inner', 'counted']
    assert not L.UNINTERRUPTED.pending and L.UNINTERRUPTED.depth == 0


def test_outside_a_block_a_sigint_interrupts_at_once(handler):
    with pytest.raises(KeyboardInterrupt):
        os.kill(os.getpid(), signal.SIGINT)
        for _ in range(1000):
            pass
        pytest.fail('not interrupted')
    with L.UNINTERRUPTED:                                # nothing pending: the block just ends
        pass


def test_an_exception_in_the_block_is_not_swallowed(handler):
    with pytest.raises(ValueError):
        with L.UNINTERRUPTED:
            raise ValueError('encode failed')
    assert L.UNINTERRUPTED.depth == 0
