"""Laser links end to end, through scripts/run.sh (issue 5): the three-arm acquisition
sequence with real light-time beams, the link states live on the status topics, and the
summary's ``links`` block."""
import numpy as np
import pytest

from gwtest import assert_always, assert_no_reorder_no_drop, text, wait_for

# the sequence A-B, B-C, C-A completes in ~2100 s with the default cone (10 µrad); 2400 s
# leaves every arm established for a while, so "held" means something
DURATION = 2400.0
STATE_TRACKING = 7
STEP_NS = 100_000_000
# a hang guard, not a speed check: the 2400 s run takes ~2 min on 2 idle cores, but over
# 15 min on a slow host beside other jobs (measured), and its first test pays for it
pytestmark = pytest.mark.timeout(3000)


@pytest.fixture(scope='module')
def acq(gw_run):
    # one process per spacecraft (the layout a host carries; the same bytes as the others,
    # tests/test_backbone.py): the suite's longest run, at half the distributed layout's cost
    return gw_run('--scenario', 'acquisition', '--duration', str(DURATION), '--layout',
                  'spacecraft', timeout=2700)


def test_all_three_arms_acquired_in_sequence_and_held(acq):
    links = acq.summary['links']
    arms = links['arms']
    assert list(arms) == ['A-B', 'B-C', 'C-A']
    t_est = []
    for name, a in arms.items():
        assert a['acquired'] and a['held'], (name, a)
        assert len(a['ends']) == 2
        roles = sorted(e['role'] for e in a['ends'])
        assert roles == ['receiver', 'transmitter']
        for e in a['ends']:
            st = e['stages_s']
            assert e['final_state'] == 'TRACKING'
            # stage order of section 3.1
            if e['role'] == 'transmitter':
                seq = ['PRE_POINTING', 'SCANNING', 'CCD_ALIGN', 'FINE', 'TRACKING']
            else:
                seq = ['PRE_POINTING', 'STARING', 'CCD_ALIGN', 'FINE', 'TRACKING']
            times = [st[s] for s in seq]
            assert times == sorted(times), (name, e['spacecraft'], st)
            # fine pointing: the QPD sees the beam to ~0.1 µrad, the partner's beam arrives
            # within a fraction of the 2 µrad divergence
            assert e['qpd_detected_fraction'] == 1.0
            assert e['qpd_residual_rad'] < 3e-7, e
            assert e['arriving_offset_rad'] < 1e-6, e
        t_est.append(a['established_s'])
    # the arms one after the other
    assert t_est == sorted(t_est)
    # an arm is scheduled only once the previous one tracks: B-C's transmitter leaves IDLE
    # after A-B is established
    bc_tx = next(e for e in arms['B-C']['ends'] if e['role'] == 'transmitter')
    assert bc_tx['stages_s']['PRE_POINTING'] >= arms['A-B']['established_s'] - 0.05


def test_each_link_end_tracks_in_time_and_never_drops(acq):
    """On the topics: each end of each arm reports TRACKING on its acquisition status
    topic within the arm's budget after the arm was scheduled (its transmitter left IDLE;
    1200 s: pre-pointing, the spiral, alignment, fine), and from then on the navigation
    solution shows that bench TRACKING at every step to the end of the run."""
    arms = acq.summary['links']['arms']
    for name, a in arms.items():
        tx = next(e for e in a['ends'] if e['role'] == 'transmitter')
        t0 = tx['stages_s']['PRE_POINTING']
        for e in a['ends']:
            sc = e['spacecraft'].lower()
            ev = acq.history(f'/sc_{sc}/navigation/acquisition')
            m = wait_for(ev, lambda r, n=name: text(r['link']) == n and int(r['state']) == STATE_TRACKING,
                         after_step=int(round(t0 * 10)), within_steps=12000,
                         what=f'{name} TRACKING')
            nav = acq.history(f'/sc_{sc}/navigation/solution')
            b = int(m.record['bench']) - 1
            assert_always(nav, lambda r: int(r['link_state'][b]) == STATE_TRACKING,
                          from_step=m.step + 1, to_step=int(DURATION * 10) - 1,
                          what=f'{name} bench {b + 1} TRACKING')


def test_link_states_on_the_status_topics(acq):
    bag = acq.bag()
    for sc in 'abc':
        ev = bag.history(f'/sc_{sc}/navigation/acquisition')
        assert len(ev) >= 10
        nav = bag.history(f'/sc_{sc}/navigation/solution')
        assert_no_reorder_no_drop(nav, STEP_NS, n_steps=int(DURATION * 10))
        last = nav.records[-1]
        assert list(last['link_state']) == [STATE_TRACKING, STATE_TRACKING]
        # laser commands follow the state machine: both lasers on at the end
        assert list(last['laser_cmd']) == [True, True]


def test_beams_carry_real_light_time(acq):
    bag = acq.bag()
    bi = bag.history('/sc_b/link/beams_in').records
    lt = np.array([r['bench'][1]['light_time_s'] for r in bi[200:]])   # B2 <- A1
    assert np.all((lt > 9.9) & (lt < 10.1))
    assert np.ptp(lt) > 1e-7          # time-varying
    assert all(r['bench'][1]['from_sc'] == 0 and r['bench'][1]['from_bench'] == 1 for r in bi[:5])
