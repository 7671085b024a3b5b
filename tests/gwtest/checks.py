"""Assertions on ordered topic histories."""
from __future__ import annotations

PER_STEP_TOPICS = ('plant/truth', 'link/beams_in', 'sensors/frame', 'navigation/solution',
                   'dfacs/cmd')


def per_step_topics(spacecraft='abc') -> list[str]:
    return [f'/sc_{s}/{t}' for s in spacecraft for t in PER_STEP_TOPICS] + ['/clock']


def assert_every_step(history, n_steps: int, step_ns: int) -> None:
    """Exactly one message per step 0..n-1, in order, stamped with simulated time t_k (the
    header stamp, or the Clock's time) and logged at that time."""
    n = len(history)
    assert n == n_steps, f'{history.topic}: {n} messages, expected {n_steps}'
    want = [k * step_ns for k in range(n_steps)]
    if history.type == 'rosgraph_msgs/msg/Clock':
        stamps = [int(r['clock']['sec']) * 10**9 + int(r['clock']['nanosec']) for r in history.records]
    else:
        stamps = history.stamp_ns
        assert history.steps == list(range(n_steps)), f'{history.topic}: steps out of order or missing'
    assert stamps == want, f'{history.topic}: stamps are not the simulated step times'
    assert history.log_ns == want, f'{history.topic}: log times are not the simulated step times'
