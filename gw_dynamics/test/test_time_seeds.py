"""Integer-nanosecond time grid and seeded random streams."""
import numpy as np
import pytest

from gw_dynamics.framework.seeds import STREAM_IDS, stream
from gw_dynamics.framework.simtime import StepClock, ns_to_stamp, s_to_ns, stamp_to_ns


def test_step_grid_is_exact_in_nanoseconds():
    c = StepClock.from_duration(100_000_000, 4000.0)
    assert c.n_steps == 40_000 and c.t_ns(39_999) == 3_999_900_000_000
    assert c.step_of(c.t_ns(12345)) == 12345
    with pytest.raises(ValueError):
        c.step_of(c.t_ns(3) + 1)
    with pytest.raises(ValueError):
        StepClock.from_duration(100_000_000, 0.05)
    assert s_to_ns(0.1) == 100_000_000
    assert stamp_to_ns(*ns_to_stamp(3_999_900_000_001)) == 3_999_900_000_001


def test_streams_repeat_for_equal_keys_and_differ_otherwise():
    a = stream(7, 'a', 'star_tracker').normal(size=8)
    np.testing.assert_array_equal(a, stream(7, 'a', 'star_tracker').normal(size=8))
    others = [stream(8, 'a', 'star_tracker'), stream(7, 'b', 'star_tracker'),
              stream(7, 'a', 'grs_readout')]
    for g in others:
        assert not np.allclose(a, g.normal(size=8))
    # all streams of all spacecraft are mutually distinct
    firsts = {stream(1, sc, n).integers(2**62) for sc in 'abc' for n in STREAM_IDS}
    assert len(firsts) == 3 * len(STREAM_IDS)
    with pytest.raises(KeyError):
        stream(1, 'a', 'nope')


def test_a_command_lines_spacecraft_list():
    from gw_dynamics.framework.constants import spacecraft_list
    assert spacecraft_list('a,b') == ['a', 'b']
    assert spacecraft_list(' c , a ') == ['c', 'a']
    assert spacecraft_list('a,,') == ['a'] and spacecraft_list('') == []
