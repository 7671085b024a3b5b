"""Laser links end to end, through scripts/run.sh (issue 5): the three-arm acquisition
sequence with real light-time beams, the link states live on the status topics, and the
summary's ``links`` block."""
import numpy as np
import pytest

from gwtest import run

# the sequence A-B, B-C, C-A completes in ~2100 s with the default cone (10 urad); 2400 s
# leaves every arm established for a while, so "held" means something
DURATION = 2400.0
STATE_TRACKING = 7


@pytest.fixture(scope='module')
def acq(tmp_path_factory):
    out = tmp_path_factory.mktemp('acq') / 'run'
    return run(out, '--scenario', 'acquisition', '--duration', str(DURATION),
               timeout=1800).check_ok()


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
            # fine pointing: the QPD sees the beam to ~0.1 urad, the partner's beam arrives
            # within a fraction of the 2 urad divergence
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


def test_link_states_on_the_status_topics(acq):
    bag = acq.bag()
    for sc in 'abc':
        ev = bag.history(f'/sc_{sc}/navigation/acquisition')
        assert len(ev) >= 10
        nav = bag.history(f'/sc_{sc}/navigation/solution')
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
