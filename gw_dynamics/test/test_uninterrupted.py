"""SIGINT between publishing a message and recording it, or in the middle of a shard's write
to the OS (gw_dynamics.framework.process.UNINTERRUPTED): the interrupt waits for the end of
the block, so both happen or neither and no byte is written twice; outside any block it
interrupts at once, as Python's default handler does."""
import os
import signal

import pytest

from gw_dynamics.framework import process as L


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


def test_a_sigint_while_a_shard_writes_to_the_os_writes_nothing_twice(handler, tmp_path,
                                                                      monkeypatch):
    """The interrupt lands right after the OS took the shard's buffer (the flaky SIGINT run:
    a shard then held one second of messages twice, 'recorded' above 'published'): deferred
    to the end of the shard's call, the buffer is reset first."""
    from gw_dynamics.bag import mcapio
    from gw_dynamics.bag.shards import ShardContents, ShardWriter, iter_mcap_tolerant
    real = os.write
    fired = []

    def write_then_interrupt(fd, data):
        n = real(fd, data)
        if not fired:
            fired.append(n)
            os.kill(os.getpid(), signal.SIGINT)      # the handler runs as this returns
        return n
    w = ShardWriter(tmp_path / 'n.mcap', '/n', flush_sim_ns=10**12, flush_wall_s=1e9)
    w.add_topic('/t', 'std_msgs/String')
    for k in range(20):
        w.write('/t', k, b'\0\1\0\0' + bytes([k]) * 8)
        if k == 9:
            w.flush(10)                                 # the file's start, without incident
            monkeypatch.setattr(mcapio.os, 'write', write_then_interrupt)
    with pytest.raises(KeyboardInterrupt):
        w.flush(20)
    monkeypatch.setattr(mcapio.os, 'write', real)
    assert fired
    w.close()
    rep = ShardContents(tmp_path / 'n.mcap')
    got = [m.log_time for _, _, m in iter_mcap_tolerant(tmp_path / 'n.mcap', rep)]
    assert got == list(range(20)) and not rep.truncated and rep.published == {'/t': 20}
