"""Assertions on ordered topic histories, in the spirit of F Prime's integration test API.

Every wait here is in *simulated* steps on the recorded history, never in wall time: a run is
deterministic, so "within N steps" has one answer whatever the machine's load.

- :func:`wait_for` — the first message satisfying a predicate within N steps (after a step);
- :func:`assert_always` / :func:`assert_never` — a predicate over a span of steps;
- :func:`assert_no_reorder_no_drop` — one message per step, in order, stamped with the step's
  simulated time (``assert_every_step`` additionally requires exactly ``n_steps``);
- :func:`assert_close_to_reference` — a field within tolerance of the same topic in a
  reference bag, step by step; :func:`assert_identical_to_reference` — bit for bit;
- :func:`assert_report_matches_summary` — report.md's Table 2 rows are summary.json's numbers.

A failing assertion says what it looked for, where, and what it saw instead (the closest
value, the first offending step).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

PER_STEP_TOPICS = ('plant/truth', 'link/beams_in', 'sensors/frame', 'navigation/solution',
                   'dfacs/cmd')


def per_step_topics(spacecraft='abc') -> list[str]:
    return [f'/sc_{s}/{t}' for s in spacecraft for t in PER_STEP_TOPICS] + ['/clock']


@dataclass
class Match:
    """A message that satisfied a :func:`wait_for`: its index in the history, its step (or
    None for topics without one), its simulated time and its decoded record."""
    index: int
    step: int | None
    t_s: float
    record: Any


def _steps(history) -> list[int | None]:
    out = []
    for r in history.records:
        try:
            out.append(int(r['step']))
        except (KeyError, ValueError, IndexError, TypeError):
            out.append(None)
    return out


def _step_of(history, i: int, step_ns: int | None) -> int | None:
    try:
        return int(history.records[i]['step'])
    except (KeyError, ValueError, IndexError, TypeError):
        if step_ns:
            return history.log_ns[i] // step_ns
        return None


def wait_for(history, predicate: Callable[[Any], bool], *, within_steps: int | None = None,
             after_step: int = 0, step_ns: int = 100_000_000, what: str = '') -> Match:
    """The first message of ``history`` at or after ``after_step`` for which
    ``predicate(record)`` is true, no later than ``after_step + within_steps`` (any time if
    None). Raises AssertionError naming the topic, the span and what was seen otherwise."""
    last = None if within_steps is None else after_step + within_steps
    seen = 0
    for i, rec in enumerate(history.records):
        k = _step_of(history, i, step_ns)
        k_eff = k if k is not None else history.log_ns[i] // step_ns
        if k_eff < after_step:
            continue
        if last is not None and k_eff > last:
            break
        seen += 1
        if predicate(rec):
            return Match(i, k, history.log_ns[i] / 1e9, rec)
    span = f'steps {after_step}..{last}' if last is not None else f'from step {after_step}'
    raise AssertionError(f'{history.topic}: no message {what or "satisfying the predicate"} '
                         f'in {span} ({seen} messages looked at, {len(history)} in the history)')


def assert_always(history, predicate: Callable[[Any], bool], *, from_step: int = 0,
                  to_step: int | None = None, step_ns: int = 100_000_000, what: str = '') -> None:
    """``predicate(record)`` holds for every message of steps ``from_step..to_step``; at
    least one message must be in that span and, with ``to_step``, the history must reach
    it (a history cut short does not pass "until step N")."""
    n = 0
    last = None
    for i, rec in enumerate(history.records):
        k = _step_of(history, i, step_ns)
        if k < from_step or (to_step is not None and k > to_step):
            continue
        n += 1
        last = k
        if not predicate(rec):
            raise AssertionError(f'{history.topic}: {what or "predicate"} fails at step {k} '
                                 f'(message {i}, t={history.log_ns[i] / 1e9:.1f} s)')
    if n == 0:
        raise AssertionError(f'{history.topic}: no message in steps {from_step}..{to_step}')
    if to_step is not None and last != to_step:
        raise AssertionError(f'{history.topic}: the history ends at step {last}, before step '
                             f'{to_step}: {what or "predicate"} not shown up to it')


def assert_never(history, predicate: Callable[[Any], bool], **kw) -> None:
    what = kw.pop('what', 'predicate')
    assert_always(history, lambda r: not predicate(r), what=f'never {what}', **kw)


def assert_no_reorder_no_drop(history, step_ns: int, *, first_step: int = 0,
                              n_steps: int | None = None) -> None:
    """Per-step topic: message i is step ``first_step + i`` (none missing, repeated or out of
    order), stamped and logged at that step's simulated time; with ``n_steps``, exactly that
    many messages."""
    n = len(history)
    if n == 0:
        raise AssertionError(f'{history.topic}: no message at all')
    if n_steps is not None and n != n_steps:
        raise AssertionError(f'{history.topic}: {n} messages, expected {n_steps}')
    if history.type == 'rosgraph_msgs/msg/Clock':
        stamps = [int(r['clock']['sec']) * 10**9 + int(r['clock']['nanosec']) for r in history.records]
        steps = [s // step_ns for s in stamps]
    else:
        stamps = list(history.stamp_ns)
        steps = _steps(history)
    for i, k in enumerate(steps):
        want = first_step + i
        if k != want:
            if k is None:
                kind = 'missing: the message has no step'
            elif k < want:
                kind = f'expected; step {k} repeated or out of order'
            elif want in steps[i + 1:]:
                kind = 'comes later: out of order'
            else:
                kind = 'dropped'
            raise AssertionError(f'{history.topic}: message {i} is step {k}, expected {want} '
                                 f'(step {want} {kind})')
        if stamps[i] != want * step_ns:
            raise AssertionError(f'{history.topic}: step {want} stamped {stamps[i]} ns, expected '
                                 f'{want * step_ns} ns')
        if history.log_ns[i] != want * step_ns:
            raise AssertionError(f'{history.topic}: step {want} logged at {history.log_ns[i]} ns, '
                                 f'expected {want * step_ns} ns')


def assert_every_step(history, n_steps: int, step_ns: int) -> None:
    """Exactly one message per step 0..n-1, in order, stamped with simulated time t_k (the
    header stamp, or the Clock's time) and logged at that time."""
    assert_no_reorder_no_drop(history, step_ns, n_steps=n_steps)


def _field(rec, name: str):
    v = rec
    for part in name.split('.'):
        v = v[part]
    return np.asarray(v, dtype=float)


def assert_close_to_reference(history, reference, field: str, *, atol: float = 0.0,
                              rtol: float = 0.0, from_step: int = 0, partial: bool = False,
                              transform: Callable[[np.ndarray], np.ndarray] | None = None) -> float:
    """``field`` (dotted path) of each message within ``atol + rtol |ref|`` of the same
    step's message in ``reference`` (a History of the same topic from a reference bag), for
    every reference step from ``from_step`` on: a step of the reference missing from the
    history fails (unless ``partial``: then the steps both have). Returns the largest
    absolute difference."""
    ref = {int(r['step']): r for r in reference.records}
    have = {int(r['step']) for r in history.records}
    missing = sorted(k for k in ref if k >= from_step and k not in have)
    if missing and not partial:
        raise AssertionError(f'{history.topic}: {len(missing)} steps of the reference are missing '
                             f'from the history (first: step {missing[0]})')
    worst, n = 0.0, 0
    for r in history.records:
        k = int(r['step'])
        if k < from_step or k not in ref:
            continue
        a, b = _field(r, field), _field(ref[k], field)
        if transform is not None:
            a, b = transform(a), transform(b)
        d = np.abs(a - b)
        lim = atol + rtol * np.abs(b)
        if np.any(~(d <= lim)):
            j = np.unravel_index(int(np.nanargmax(np.where(np.isnan(d), np.inf, d - lim))), d.shape) \
                if d.ndim else ()
            idx = f'[{",".join(str(int(x)) for x in j)}]' if j else ''
            raise AssertionError(f'{history.topic}: {field}{idx} at step {k}: '
                                 f'{a[j] if d.ndim else a} vs reference {b[j] if d.ndim else b} '
                                 f'(|diff| {d[j] if d.ndim else d:.3g} > {lim[j] if d.ndim else lim:.3g})')
        worst = max(worst, float(np.max(d)) if d.size else 0.0)
        n += 1
    if n == 0:
        raise AssertionError(f'{history.topic}: no common step with the reference from step {from_step}')
    return worst


# the one field that differs between two runs of the same seed and configuration: the run's
# identity in its status records (NodeStatus.run_id); everything else is the same bytes
RUN_IDENTITY = {'/gw/status': 'run_id'}


def _same(history, reference, i) -> bool:
    field = RUN_IDENTITY.get(history.topic)
    if field is None:
        return history.raw[i] == reference.raw[i]
    return _without(history.records[i], field) == _without(reference.records[i], field)


def _without(rec, field: str):
    if isinstance(rec, dict):
        return {k: v for k, v in rec.items() if k != field}
    return [(n, rec[n].tolist() if hasattr(rec[n], 'tolist') else rec[n])
            for n in rec.dtype.names if n not in (field, f'{field}__len')]


def assert_identical_to_reference(history, reference) -> None:
    """The same CDR bytes at the same log times, message for message, as the reference
    history (on /gw/status: the same records but for the run's identity, RUN_IDENTITY)."""
    n = min(len(history), len(reference))
    for i in range(n):
        if history.log_ns[i] != reference.log_ns[i]:
            raise AssertionError(f'{history.topic}: message {i} logged at {history.log_ns[i]} ns, '
                                 f'the reference at {reference.log_ns[i]} ns')
        if not _same(history, reference, i):
            raise AssertionError(f'{history.topic}: message {i} (log t={history.log_ns[i] / 1e9:.1f} s) '
                                 'differs from the reference')
    if len(history) != len(reference):
        raise AssertionError(f'{history.topic}: {len(history)} messages, reference has {len(reference)}')


def assert_report_matches_summary(text: str, summary: dict) -> None:
    """The Table 2 rows of report.md (the estimator in the loop, or in a replay's report the
    one replayed open loop: e_e and ERR per axis, and the star tracker's e_m) are the
    summary's numbers, as printed (4 significant digits, ERR in % with 2 decimals)."""
    m = summary['metrics']['spacecraft']
    seen = set()
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip().strip('|').split('|')]
        if len(cells) != 6 or cells[0].lower() not in m:
            continue
        x = m[cells[0].lower()]
        vals = [float(c.replace('%', '').strip()) for c in cells[3:]]
        ran = 'in the loop' in cells[1] or 'replayed open loop' in cells[1]
        if cells[2] == 'ERR' and ran:
            assert vals == [round(100 * e, 2) for e in x['err']], (line, x['err'])
            seen.add((cells[0], 'err'))
        elif cells[2].startswith('ē_e') and ran:
            assert vals == [float(f'{e:.3e}') for e in x['e_e_rad']], (line, x['e_e_rad'])
            seen.add((cells[0], 'e_e'))
        elif cells[2].startswith('ē_m'):
            assert vals == [float(f'{e:.3e}') for e in x['e_m_rad']], (line, x['e_m_rad'])
            seen.add((cells[0], 'e_m'))
    assert len(seen) == 3 * len(m), f'Table 2 rows missing from report.md: {sorted(seen)}'
