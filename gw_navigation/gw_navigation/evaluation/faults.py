"""What the flight software made of the faults injected on purpose (ground-side evaluation,
from the bag): each fault of the schedule (gw_dynamics.framework.faults, as summary.json's
``faults.injected`` lists it) matched with the on-board FDIR events navigation published
(``/sc_X/fdir/events``, gw_navigation.fdir), and the attitude estimation error around it.

Per fault: ``detected_s`` (the first detection or isolation of its unit at or after its
start, before its end plus ``match_s``) with the check that saw it and the latency;
``isolated_s`` (its first isolation from then on, None if it was only detected);
``recovered_s`` (the first recovery of that unit after the detection) and how long after
the fault's end; for a PAAM fault the emitted beam's mispointing (``emission_error``); for
the attitude estimation error (``estimation_error``) and the true pointing error against
guidance's reference (``pointing_error``, the control error): the peak over the fault and
``settle_s`` after it (not past the next fault's start on that spacecraft), the nominal
level before it (median |error| over the ``settle_s`` before the start) and the time after
the end (a lasting fault: after its recovery) until the error is back within its
requirement, twice that level (the paper sets none), and stays so for ``hold_s``. A link lost on a spacecraft while the remote spacecraft's fault mispointed
its beam is a ``consequence`` of that fault. Other events matched to no fault are
``unexpected`` (false detections, or outages the truth had of its own: a bright body in the
tracker's baffle is flagged invalid as well).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from gw_dynamics.framework.module import quat
from gw_navigation.evaluation.analysis import _s, load_topics, rotvec_errors

ONSET = ('detected', 'isolated')


def events_of(records, step_s: float) -> list[dict]:
    return [{'t_s': round(int(r['step']) * step_s, 3), 'step': int(r['step']),
             'unit': _s(r['unit']), 'kind': _s(r['kind']), 'check': _s(r['check']),
             'action': _s(r['action']), 'value': float(r['value'])} for r in records]


def fdir_units(fault: dict) -> tuple[str, ...]:
    """The units whose FDIR events answer an injected fault: a thruster's fault is answered
    by that thruster's isolation, or by a detection no thruster explained; a GRS fault by its
    test mass's channel; a cut beam by the receiving bench's link; a PAAM's by that bench's
    PAAM."""
    if fault['unit'] == 'thruster':
        return (f"thruster_{fault['thruster']}", 'thrusters')
    if fault['unit'] == 'grs':
        return (f"grs_tm{fault['test_mass']}",)
    if fault['unit'] == 'laser_link':
        return (f"laser_link_{receiver(fault)[1]}",)
    if fault['unit'] == 'paam':
        return (f"paam_{fault['bench']}",)
    return (fault['unit'],)


def receiver(fault: dict) -> tuple[str, int]:
    """(spacecraft, bench) that receives the beam a laser link fault cuts."""
    from gw_dynamics.framework.constants import SPACECRAFT
    from gw_dynamics.models import geometry as G
    sc = SPACECRAFT.index(fault['spacecraft'])
    r = G.remote_of(sc, int(fault['bench']))
    return SPACECRAFT[r], G.bench_towards(r, sc)


def seen_on(fault: dict) -> str:
    """The spacecraft whose FDIR sees a fault: a cut beam's receiver, else the one struck."""
    return receiver(fault)[0] if fault['unit'] == 'laser_link' else fault['spacecraft']


def match(injected: list[dict], events: list[dict], match_s: float = 30.0) -> tuple[list, list]:
    """(per fault: its detection and recovery events or None, the unmatched onsets).
    ``events`` of one spacecraft in time order."""
    used = set()
    out = []
    for f in sorted(injected, key=lambda f: f['start_s']):
        end = f['end_s']
        units = fdir_units(f)
        det = next((i for i, e in enumerate(events)
                    if i not in used and e['unit'] in units and e['kind'] in ONSET
                    and e['t_s'] >= f['start_s'] - 1e-9
                    and (end is None or e['t_s'] <= end + match_s)), None)
        rec = None
        if det is not None:
            used.add(det)
            rec = next((i for i in range(det + 1, len(events))
                        if events[i]['unit'] in units and events[i]['kind'] == 'recovered'), None)
            # an isolation that follows the detection in the same fault (a frozen tracker
            # first excluded, say) belongs to it as well
            for i in range(det + 1, rec if rec is not None else len(events)):
                if events[i]['unit'] in units and events[i]['kind'] in ONSET:
                    used.add(i)
        out.append((f, None if det is None else events[det], None if rec is None else events[rec]))
    unmatched = [e for i, e in enumerate(events) if e['kind'] in ONSET and i not in used]
    return out, unmatched


def error_around(t_s: np.ndarray, err: np.ndarray, start: float, end: float | None,
                 settle_s: float, hold_s: float, limit_s: float | None = None,
                 back_from_s: float | None = None) -> dict:
    """The estimation error |e| around one fault: its nominal level before, its peak over the
    fault and ``settle_s`` after (not past ``limit_s``: the next fault's start), and how long
    after ``back_from_s`` (default: the fault's end; a lasting fault's recovery) it is back
    within twice the nominal level for ``hold_s``."""
    before = (t_s >= start - settle_s) & (t_s < start)
    nominal = float(np.median(err[before])) if before.any() else None
    stop = (end if end is not None else t_s[-1]) + settle_s
    if limit_s is not None:
        stop = min(stop, limit_s)
    during = (t_s >= start) & (t_s < stop)
    out = {'nominal_rad': nominal,
           'peak_rad': float(err[during].max()) if during.any() else None,
           'back_within_s': None}
    ref = end if back_from_s is None else back_from_s
    if nominal is None or ref is None:
        return out
    after = (t_s >= ref) & (t_s < (limit_s if limit_s is not None else np.inf))
    ok = err <= 2.0 * nominal
    idx = np.nonzero(after)[0]
    n_hold = max(1, int(round(hold_s / max(1e-9, t_s[1] - t_s[0])))) if len(t_s) > 1 else 1
    run = 0
    for i in idx:
        run = run + 1 if ok[i] else 0
        if run >= n_hold:
            out['back_within_s'] = round(float(t_s[i - n_hold + 1] - ref), 3)
            break
    return out


def remote_fault(event: dict, sc: str, injected: list[dict], within_s: float):
    """The fault of the remote spacecraft that explains a link's loss on ``sc``: one that
    moves its pointing (POINTING_UNITS: its beam mispointed while the fault lasted or
    settled, ``within_s`` after its end, or its start for a lasting one; a PAAM's: the
    bench whose beam reaches ``sc``), else None."""
    if not event['unit'].startswith('laser_link_'):
        return None
    from gw_dynamics.framework.constants import SPACECRAFT
    from gw_dynamics.models import geometry as G
    bench = int(event['unit'].rsplit('_', 1)[1])
    remote = SPACECRAFT[G.remote_of(SPACECRAFT.index(sc), bench)]
    for f in injected:
        end = f['end_s'] if f['end_s'] is not None else f['start_s']
        if f['spacecraft'] == remote and f['unit'] in POINTING_UNITS and \
                f['start_s'] <= event['t_s'] <= end + within_s:
            # a PAAM mispoints only its own bench's beam
            if f['unit'] == 'paam' and \
                    G.remote_of(SPACECRAFT.index(remote), int(f['bench'])) != SPACECRAFT.index(sc):
                continue
            return f
    return None


# the units whose faults move a spacecraft's pointing or its beams' (and so its beams at the
# others)
POINTING_UNITS = ('thruster', 'star_tracker', 'paam')


def paam_error(d: dict, sc: str, bench: int, step_s: float, fault: dict) -> dict:
    """A PAAM fault's cost: the largest angle between where the bench's mechanism sat (the
    truth) and where DFACS commanded it for that step, over the fault's window: the emitted
    beam's mispointing it caused (the PAAM turns the beam by its angles)."""
    cmd = {int(r['step']): np.asarray(r['paam_rad'], dtype=float)
           for r in d.get(f'/sc_{sc}/dfacs/cmd', [])}
    i = slice(2 * bench - 2, 2 * bench)
    end = fault['end_s'] if fault['end_s'] is not None else np.inf
    peak = None
    for r in d.get(f'/sc_{sc}/plant/truth', []):
        k = int(r['step'])
        if fault['start_s'] <= k * step_s <= end + 1e-9 and k - 1 in cmd:
            e = float(np.hypot(*(np.asarray(r['paam_rad'], dtype=float)[i] - cmd[k - 1][i])))
            peak = e if peak is None else max(peak, e)
    return {'peak_rad': peak}


def fault_metrics(bag: Path, spacecraft: list[str], step_s: float, injected: list[dict],
                  settle_s: float = 60.0, hold_s: float = 10.0,
                  consequence_s: float = 200.0) -> dict:
    """summary.json's ``faults`` evaluation: ``per_fault`` (the module's text),
    ``consequences`` (per spacecraft: a link lost while the remote spacecraft's fault
    mispointed its beam, up to ``consequence_s`` after it) and ``unexpected`` onsets."""
    topics = []
    for sc in spacecraft:
        topics += [f'/sc_{sc}/fdir/events', f'/sc_{sc}/plant/truth', f'/sc_{sc}/navigation/solution']
        if any(f['unit'] == 'paam' and f['spacecraft'] == sc for f in injected):
            topics.append(f'/sc_{sc}/dfacs/cmd')
    d = load_topics(bag, topics, copy=False)
    per_fault, unexpected, consequences = [], {}, {}
    for sc in spacecraft:
        events = events_of(d.get(f'/sc_{sc}/fdir/events', []), step_s)
        # a killed flight process is the supervisor's to see (summary.json faults.restarts)
        mine = [f for f in injected if seen_on(f) == sc and f['unit'] != 'flight_software']
        matched, rest = match(mine, events)
        knock_on = [e for e in rest if remote_fault(e, sc, injected, consequence_s)]
        if knock_on:
            consequences[sc] = knock_on
        rest = [e for e in rest if e not in knock_on]
        if rest:
            unexpected[sc] = rest
        if not matched:
            continue
        truth = {int(r['step']): quat(r['q_bi']) for r in d.get(f'/sc_{sc}/plant/truth', [])}
        nav = [(int(r['step']), quat(r['q_bi_est']), quat(r['q_bi_ref']))
               for r in d.get(f'/sc_{sc}/navigation/solution', [])
               if bool(r['valid']) and int(r['step']) in truth]
        if nav:
            steps = np.array([x[0] for x in nav])
            q_true = np.array([truth[k] for k in steps])
            err = np.linalg.norm(rotvec_errors(q_true, np.array([x[1] for x in nav])), axis=1)
            # the true pointing (control) error: the attitude against guidance's reference
            point = np.linalg.norm(rotvec_errors(np.array([x[2] for x in nav]), q_true), axis=1)
            t = steps * step_s
        starts = sorted(x['start_s'] for x in mine)
        for f, det, rec in matched:
            later = [x for x in starts if x > f['start_s'] + 1e-9]
            row = {'fault': f, 'detected_s': None, 'latency_s': None, 'check': None,
                   'action': None, 'isolated_s': None, 'recovered_s': None,
                   'recovery_after_end_s': None}
            if det is not None:
                row.update(detected_s=det['t_s'], latency_s=round(det['t_s'] - f['start_s'], 3),
                           check=det['check'], action=det['action'])
                units = fdir_units(f)
                row['isolated_s'] = next(
                    (e['t_s'] for e in events if e['unit'] in units and e['kind'] == 'isolated'
                     and det['t_s'] <= e['t_s'] <= (rec['t_s'] if rec else np.inf)), None)
            if rec is not None:
                row['recovered_s'] = rec['t_s']
                if f['end_s'] is not None:
                    row['recovery_after_end_s'] = round(rec['t_s'] - f['end_s'], 3)
            if f['unit'] == 'paam':
                row['emission_error'] = paam_error(d, sc, int(f['bench']), step_s, f)
            if nav:
                for key, e in (('estimation_error', err), ('pointing_error', point)):
                    row[key] = error_around(
                        t, e, f['start_s'], f['end_s'], settle_s, hold_s,
                        limit_s=later[0] if later else None,
                        back_from_s=None if f['end_s'] is not None else row['recovered_s'])
            per_fault.append(row)
    return {'per_fault': per_fault, 'consequences': consequences, 'unexpected': unexpected}
