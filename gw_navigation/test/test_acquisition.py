"""Laser link acquisition (gw_navigation.acquisition, reference paper section 3.1).

The spiral is checked by brute force (a dense grid of the uncertainty cone against the scan
path the transmitter is actually commanded along, step by step), the state machines by
synthetic CCD/QPD inputs, and one navigation-module run checks that an established link is
kept while the spacecraft acquires its next arm. The link budget used for the detection
radius is rebuilt here from the parameters (Gaussian far field, as gw_dynamics.models.link.core writes
it), not taken from the code under test.
"""
import math

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.spatial import cKDTree

from gw_dynamics.framework.params import ConfigError, load_node_params
from gw_dynamics.runner.spec import config_files
from gw_navigation import acquisition as A

DT = 0.1
C = 299_792_458.0


def params(**over):
    return load_node_params(config_files(), '/sc_a/navigation', over)


@pytest.fixture(scope='module')
def p():
    return params()


@pytest.fixture(scope='module')
def ap(p):
    return A.AcqParams.from_params(p)


def divergence(p):
    """Far-field divergence half-angle of the Gaussian beam, lambda / (pi w0), as the flight
    software knows the payload."""
    pl = p['onboard']['payload']
    return pl['wavelength_m'] / (math.pi * pl['beam_waist_m'])


def scan_path(ap, cone, dt=DT, extra_s=40.0):
    """The offsets a transmitter is commanded along, one per navigation step, from the start
    of SCANNING until it gives up (scan_duration + 40 s, LinkEnd.step)."""
    end = A.LinkEnd(ap, 0, 1, 1)
    end.state, end.t_state, end.cone = A.SCANNING, 0.0, cone
    n = int(math.ceil((ap.scan_duration(cone) + extra_s) / dt)) + 1
    t = np.arange(n) * dt
    return t, np.array([end.scan_offset(float(x)) for x in t])


def cone_grid(cone, h):
    xs = np.arange(-cone, cone + h / 2, h)
    x, y = np.meshgrid(xs, xs)
    m = x * x + y * y <= cone * cone * (1 + 1e-12)
    return np.c_[x[m], y[m]]


# ----------------------------------------------------------------------------- parameters
def test_pitch_and_speed_are_derived_from_the_beam_divergence():
    over = {'navigation.acquisition.pitch_divergences': 0.8,
            'navigation.acquisition.dwell_divergences': 0.5,
            'navigation.acquisition.dwell_s': 20.0, 'onboard.payload.beam_waist_m': 0.2}
    for o in ({}, over):
        pp = params(**o)
        a = A.AcqParams.from_params(pp)
        acq = pp['navigation']['acquisition']
        theta = divergence(pp)
        assert a.pitch_rad == pytest.approx(acq['pitch_divergences'] * theta, rel=1e-14)
        assert a.speed_radps == pytest.approx(acq['dwell_divergences'] * theta / acq['dwell_s'],
                                              rel=1e-14)
    # the nominal numbers: theta = 1.064 um / (pi 0.17 m) = 1.992 µrad, ~ the paper's 2 µrad
    a = A.AcqParams.from_params(params())
    assert a.pitch_rad == pytest.approx(1.9922e-6, rel=1e-4)


@pytest.mark.parametrize('arm', ['A-A', 'A-D', 'AB'])
def test_a_bad_arm_in_the_sequence_is_a_config_error(arm):
    with pytest.raises(ConfigError):
        A.AcqParams.from_params(params(**{'navigation.acquisition.sequence': ['A-B', arm]}))


# ----------------------------------------------------------------------------- spiral
def test_spiral_length_is_the_arc_length_and_spiral_point_inverts_it(ap):
    b = ap.pitch_rad / (2 * math.pi)
    for r_max in (0.3e-6, 2e-6, 1e-5, 2.25e-5):
        # arc length of r = b phi: integral of sqrt(r^2 + (dr/dphi)^2) dphi
        ref, _ = quad(lambda phi: b * math.hypot(phi, 1.0), 0.0, r_max / b, epsabs=0,
                      epsrel=1e-13, limit=200)
        assert A.spiral_length(r_max, ap.pitch_rad) == pytest.approx(ref, rel=1e-11)
    length = A.spiral_length(ap.cone_rad, ap.pitch_rad)
    for s in np.r_[1e-9, np.linspace(0.0, 1.0, 23)[1:] * length]:
        r, phi = A.spiral_point(float(s), ap.pitch_rad)
        assert r == pytest.approx(b * phi, rel=1e-14)          # on the spiral
        assert A.spiral_length(r, ap.pitch_rad) == pytest.approx(s, rel=1e-10)
    # the end of the spiral is the edge of the cone
    assert A.spiral_point(length, ap.pitch_rad)[0] == pytest.approx(ap.cone_rad, rel=1e-10)
    # uncapped, the scan runs at `speed` all along; capped, the inner turns at the turn rate
    import dataclasses
    free = dataclasses.replace(ap, max_turn_radps=math.inf)
    assert free.scan_duration(ap.cone_rad) == pytest.approx(length / ap.speed_radps, rel=1e-14)
    r_c = ap.speed_radps / ap.max_turn_radps
    assert r_c < ap.cone_rad
    t_c = r_c / b / ap.max_turn_radps
    assert ap.scan_duration(ap.cone_rad) == pytest.approx(
        t_c + (length - A.spiral_length(r_c, ap.pitch_rad)) / ap.speed_radps, rel=1e-12)


def test_the_spiral_turn_rate_is_capped_and_the_path_continuous(ap):
    """Inside r_c = speed / max_turn the spiral turns at max_turn (not speed / r, which
    grows without bound at the centre); outside it runs at speed; the two join without a
    jump of position or speed."""
    dt = 0.1
    t = np.arange(0.0, ap.scan_duration(ap.cone_rad), dt)
    rp = np.array([ap.spiral_at(float(x)) for x in t])
    xy = np.c_[rp[:, 0] * np.cos(rp[:, 1]), rp[:, 0] * np.sin(rp[:, 1])]
    turn = np.diff(rp[:, 1]) / dt
    assert turn.max() <= ap.max_turn_radps * (1 + 1e-9)
    v = np.hypot(*np.diff(xy, axis=0).T) / dt
    assert v.max() <= ap.speed_radps * 1.001                     # never faster than speed
    assert np.abs(np.diff(v)).max() < 1e-3 * ap.speed_radps       # no jump at r_c
    assert np.all(np.diff(rp[:, 0]) >= 0)


def test_adjacent_turns_of_the_scan_are_one_pitch_apart(ap):
    """Along any ray from the centre the commanded path crosses at radii one pitch apart
    (the gap between turns is the pitch = one divergence half-angle)."""
    t, path = scan_path(ap, ap.cone_rad, extra_s=0.0)
    r = np.hypot(path[:, 0], path[:, 1])
    ang = np.unwrap(np.arctan2(path[:, 1], path[:, 0]))
    assert np.all(np.diff(ang[1:]) > 0)                     # turns one way, never back
    for a0 in (0.3, 2.0, 4.5):
        radii = [np.interp(a0 + 2 * math.pi * k, ang[1:], r[1:])
                 for k in range(int((ang[-1] - a0) / (2 * math.pi)) + 1)]
        gaps = np.diff(radii)
        assert len(gaps) >= 3
        np.testing.assert_allclose(gaps, ap.pitch_rad, rtol=2e-3)


def test_spiral_covers_the_whole_cone_without_gaps_larger_than_the_divergence(p, ap):
    """Every point of the uncertainty cone (0.1 µrad grid, 31 000 points) lies within one
    divergence half-angle of a position the transmitter is commanded to (one per 0.1 s
    navigation step), for the first cone and for the wider cone of a retry. In the interior
    the worst point is midway between two turns (pitch / 2); the worst of all is at the
    rim, where the last turn has left a gap of up to ~0.87 pitch that the 40 s of scanning
    along the rim after the spiral's end only partly fills: still < 1 divergence."""
    theta = divergence(p)
    for cone, h in ((ap.cone_rad, 0.1e-6), (ap.cone_rad * ap.cone_growth, 0.2e-6)):
        t, path = scan_path(ap, cone)
        assert np.hypot(path[:, 0], path[:, 1]).max() <= cone * (1 + 1e-12)   # stays in the cone
        assert np.abs(path[0]).max() == 0.0                                    # starts on the axis
        grid = cone_grid(cone, h)
        d, _ = cKDTree(path).query(grid)
        assert d.max() < theta, (cone, d.max() / theta)
        r = np.hypot(grid[:, 0], grid[:, 1])
        inner = r <= cone - ap.pitch_rad
        # midway between turns: half a pitch (+ the grid and path sampling, < 1 %)
        assert d[inner].max() == pytest.approx(ap.pitch_rad / 2, rel=0.01)


def test_every_point_of_the_cone_stays_lit_for_the_round_trip(p, ap):
    """dwell: the spiral advances one divergence every dwell_s (slower inside the radius
    where its turn rate is capped), so a point on the path stays within one divergence of the
    axis for 2 theta / (local speed) >= 2 dwell_s = 20 s (the config's "~2 x 10 s");
    and every point of the cone (the worst ones too, between turns and at the rim) stays in
    the part of the beam the CCD can detect for at least the round trip 2 L / c (the
    longest arm of the year, 3.014e9 m), in a single pass."""
    theta = divergence(p)
    acq = p['navigation']['acquisition']
    t, path = scan_path(ap, ap.cone_rad)
    # point on the path, at the middle of the scan: time within theta of the axis
    i0 = len(t) // 2
    d0 = np.hypot(*(path - path[i0]).T)
    lit = t[d0 < theta]
    lit = lit[np.abs(lit - t[i0]) < 4 * acq['dwell_s']]     # this pass only (turns are 1 pitch apart)
    v_local = np.hypot(*(path[i0 + 1] - path[i0 - 1])) / (2 * DT)
    assert v_local <= ap.speed_radps * (1 + 1e-6)
    assert lit.max() - lit.min() == pytest.approx(2 * theta / v_local, rel=0.02)
    assert lit.max() - lit.min() >= 2 * acq['dwell_s'] / acq['dwell_divergences'] - 2 * DT
    # detection radius: received power 2 P / (pi (theta L)^2) exp(-2 (off/theta)^2) x aperture
    # above the CCD threshold, and within the link's max offset
    arm = 3.014e9
    tp = load_node_params(config_files(), '/sc_a/sensors')     # the true payload and CCD
    aperture = math.pi * tp['payload']['telescope_diameter_m'] ** 2 / 4
    p0 = 2 * tp['payload']['laser_power_w'] / (math.pi * (theta * arm) ** 2) * aperture
    r_det = theta * min(math.sqrt(0.5 * math.log(p0 / tp['sensors']['ccd']['threshold_w'])),
                        tp['link']['max_offset_divergences'])
    assert r_det > 1.5 * theta                              # ~2.05 theta for these numbers
    round_trip = 2 * arm / C
    grid = cone_grid(ap.cone_rad, 0.25e-6)
    worst = np.inf
    for chunk in np.array_split(grid, 20):
        inside = np.hypot(chunk[:, None, 0] - path[None, :, 0],
                          chunk[:, None, 1] - path[None, :, 1]) < r_det
        for row in inside:
            # longest run of consecutive lit steps
            e = np.flatnonzero(np.diff(np.r_[0, row.astype(np.int8), 0]))
            worst = min(worst, ((e[1::2] - e[::2]).max() - 1) * DT)
    assert worst >= round_trip, (worst, round_trip)


def test_tangent_basis_is_orthonormal_and_oriented_like_the_paa_convention():
    rng = np.random.default_rng(5)
    for _ in range(20):
        v = rng.normal(size=3)
        v /= np.linalg.norm(v)
        e_z = rng.normal(size=3)
        e_z -= 0.5 * (e_z @ v) * v                     # not orthogonal to v: projected out
        e_z /= np.linalg.norm(e_z)
        u, w = A.tangent_basis(v, e_z)
        m = np.c_[v, u, w]
        np.testing.assert_allclose(m.T @ m, np.eye(3), atol=1e-14)
        assert abs(u @ e_z) < 1e-14                    # u in the bench plane
        assert w @ e_z > 0                             # w out of it, towards +z_b
        # in-plane offsets positive about z_b (as the in-plane PAA: y_T = z_T x x_T)
        np.testing.assert_allclose(u, np.cross(w, v), atol=1e-15)
        assert np.cross(v, u) @ e_z > 0


# ----------------------------------------------------------------------------- state machine
def roles(ap):
    out = {}
    for sc in range(3):
        for bench in (1, 2):
            e = A.LinkEnd(ap, sc, bench, 1)
            out['ABC'[sc] + str(bench)] = (e.arm, e.order, e.role)
    return out


def test_roles_follow_the_arm_sequence(ap):
    """The first spacecraft of an arm transmits; A1/B2 serve A-B, B1/C2 B-C, C1/A2 C-A."""
    assert roles(ap) == {'A1': ('A-B', 0, A.TRANSMITTER), 'B2': ('A-B', 0, A.RECEIVER),
                         'B1': ('B-C', 1, A.TRANSMITTER), 'C2': ('B-C', 1, A.RECEIVER),
                         'C1': ('C-A', 2, A.TRANSMITTER), 'A2': ('C-A', 2, A.RECEIVER)}


class Driver:
    """Steps one LinkEnd on the simulated clock with synthetic local observations."""

    def __init__(self, end):
        self.end = end
        self.k = 0
        self.trace = []                                  # (t, state, laser, |scan offset|)

    @property
    def t(self):
        return self.k * DT

    def run(self, duration, prev=True, err=1e-7, ccd=None, qpd=None, offset=None, until=None):
        """Run ``duration`` s (or until the state is ``until``); ccd/qpd: (lambda, eta) or None."""
        n = int(round(duration / DT))
        for _ in range(n):
            t = self.t
            self.end.step(t, prev, err, (ccd is not None, *(ccd or (0.0, 0.0))),
                          (qpd is not None, *(qpd or (0.0, 0.0))),
                          offset if ccd is not None else None)
            self.trace.append((t, self.end.state, self.end.laser_on(t),
                               math.hypot(*self.end.scan_offset(t))))
            self.k += 1
            if until is not None and self.end.state == until:
                return t
        return None

    def entered(self, state):
        """Times the end entered ``state`` (from its history)."""
        return [t for t, s, _ in self.end.history if s == state]

    def lasers(self, t0, t1):
        return {las for t, s, las, _ in self.trace if t0 <= t < t1}

    def scan_radius(self, t0, t1):
        return max(r for t, s, _, r in self.trace if t0 <= t < t1)


def test_transmitter_runs_the_documented_sequence_with_its_laser():
    """A1, transmitter of A-B: PRE_POINTING -> SCANNING -> CCD_ALIGN -> ROUGH -> FINE ->
    TRACKING, each transition on its own documented condition and not before."""
    ap = A.AcqParams.from_params(params())
    d = Driver(A.LinkEnd(ap, 0, 1, 1))
    d.run(30.0, err=5e-6)                        # attitude not settled (> settle_rad)
    assert d.end.state == A.PRE_POINTING and d.lasers(0, 30) == {False}
    d.run(40.0, err=1e-6)                        # settled: SCANNING after settle_s
    (t_scan,) = d.entered(A.SCANNING)
    assert t_scan == pytest.approx(30.0 + ap.settle_s, abs=1.5 * DT)
    d.run(250.0)                                 # scanning, nothing seen
    assert d.end.state == A.SCANNING and d.lasers(t_scan, d.t) == {True}
    r = math.hypot(*d.end.scan_offset(d.t - DT))
    assert r == pytest.approx(ap.spiral_at(d.t - DT - t_scan)[0])
    off = d.end.desired_offset(d.t - DT)         # ground-navigation direction + spiral
    du, dw = d.end.scan_offset(d.t - DT)
    np.testing.assert_allclose(off, d.end.ground_err + [du, dw], rtol=0, atol=1e-18)
    t_det = d.t
    seen = (1.3e-6, -0.7e-6)
    d.run(10.0, ccd=(5e-7, 1e-7), offset=seen)   # the receiver's answer: CCD sees it
    assert d.entered(A.CCD_ALIGN) == [pytest.approx(t_det, abs=1e-9)]
    assert d.lasers(t_det, d.t) == {False}       # the transmitter aligns dark
    np.testing.assert_allclose(d.end.desired_offset(d.t), seen, rtol=1e-12)  # on what it sees
    assert d.end.state == A.CCD_ALIGN            # CCD error 5.1e-7 > align_rad: not aligned
    t_al = d.t
    d.run(30.0, ccd=(1e-7, -1e-7), offset=seen)  # aligned, QPD sees nothing
    (t_rough,) = d.entered(A.ROUGH)
    assert t_rough == pytest.approx(t_al + ap.align_s, abs=1.5 * DT)
    d.run(60.0, ccd=(1e-7, -1e-7), offset=seen)
    assert d.end.state == A.ROUGH
    # lasers in turn: the transmitter is dark in the first half period, lit in the second
    half = ap.rough_period_s / 2
    assert d.lasers(t_rough, t_rough + half - DT) == {False}
    assert d.lasers(t_rough + half + DT, t_rough + 2 * half - DT) == {True}
    assert d.lasers(t_rough + 2 * half + DT, t_rough + 3 * half - DT) == {False}
    t_q = d.t
    d.run(10.0, ccd=(1e-7, -1e-7), qpd=(2e-7, 0.0), offset=seen)   # QPD sees, error > fine_rad
    assert d.entered(A.FINE) == [pytest.approx(t_q, abs=1e-9)]
    assert d.end.state == A.FINE and d.lasers(t_q, d.t) == {True}
    t_f = d.t
    d.run(40.0, ccd=(1e-7, -1e-7), qpd=(5e-8, -3e-8), offset=seen)
    (t_tr,) = d.entered(A.TRACKING)
    assert t_tr == pytest.approx(t_f + ap.fine_s, abs=1.5 * DT)
    assert d.lasers(t_tr, d.t) == {True}
    assert [s for _, s, _ in d.end.history] == [A.PRE_POINTING, A.SCANNING, A.CCD_ALIGN,
                                                 A.ROUGH, A.FINE, A.TRACKING]
    assert d.end.attempt == 1 and all(why for _, _, why in d.end.history)


def test_receiver_runs_the_documented_sequence_and_answers_when_pointed():
    """B2, receiver of A-B: PRE_POINTING (from the start, whatever the other arms do) ->
    STARING (dark) -> CCD_ALIGN (laser on once pointed within answer_rad, and kept on) ->
    FINE directly when the QPD already sees the beam after alignment -> TRACKING."""
    ap = A.AcqParams.from_params(params())
    d = Driver(A.LinkEnd(ap, 1, 2, 1))
    assert (d.end.arm, d.end.role) == ('A-B', A.RECEIVER)
    d.run(25.0, prev=False, err=1e-6)
    assert d.entered(A.PRE_POINTING) == [0.0]
    (t_st,) = d.entered(A.STARING)
    assert t_st == pytest.approx(ap.settle_s, abs=1.5 * DT)
    d.run(200.0, prev=False)
    assert d.end.state == A.STARING and d.lasers(0.0, d.t) == {False}
    t_det = d.t
    seen = (-0.4e-6, 0.9e-6)
    d.run(5.0, prev=False, err=3e-6, ccd=(3e-6, 0.0), offset=seen)    # seen, not pointed yet
    assert d.entered(A.CCD_ALIGN) == [pytest.approx(t_det, abs=1e-9)]
    assert d.lasers(t_det, d.t) == {False}
    t_ans = d.t
    d.run(1.0, prev=False, err=5e-7, ccd=(4e-7, 0.0), offset=seen)    # within answer_rad
    assert d.lasers(t_ans, d.t) == {True}
    d.run(2.0, prev=False, err=3e-6, ccd=(4e-7, 0.0), offset=seen)    # the answer stays on
    assert d.lasers(t_ans, d.t) == {True} and d.end.state == A.CCD_ALIGN
    t_al = d.t
    d.run(20.0, prev=False, err=1e-7, ccd=(1e-7, 1e-7), qpd=(3e-8, 0.0), offset=seen)
    (t_fine,) = d.entered(A.FINE)
    assert t_fine == pytest.approx(t_al + ap.align_s, abs=1.5 * DT)
    assert [why for _, s, why in d.end.history if s == A.FINE] == \
        ['aligned on the incoming beam; QPD sees it']
    d.run(30.0, prev=False, err=1e-7, ccd=(1e-7, 1e-7), qpd=(3e-8, 0.0), offset=seen)
    assert [s for _, s, _ in d.end.history] == [A.PRE_POINTING, A.STARING, A.CCD_ALIGN,
                                                 A.FINE, A.TRACKING]
    assert d.lasers(t_fine, d.t) == {True}


def test_transmitter_waits_for_its_previous_arm():
    """B1 transmits B-C only once B's end of A-B tracks: idle and dark until then."""
    ap = A.AcqParams.from_params(params())
    d = Driver(A.LinkEnd(ap, 1, 1, 1))
    d.run(1000.0, prev=False)
    assert d.end.state == A.IDLE and d.end.history == [] and d.lasers(0, d.t) == {False}
    d.run(1.0, prev=True)
    assert d.entered(A.PRE_POINTING) == [pytest.approx(1000.0, abs=1e-9)]


def test_an_arm_outside_the_sequence_stays_idle():
    ap = A.AcqParams.from_params(params(**{'navigation.acquisition.sequence': ['A-B']}))
    for sc, bench in ((1, 1), (2, 2), (2, 1), (0, 2)):
        d = Driver(A.LinkEnd(ap, sc, bench, 1))
        assert d.end.order is None
        d.run(100.0, prev=True, ccd=(0.0, 0.0), qpd=(0.0, 0.0), offset=(0.0, 0.0))
        assert d.end.state == A.IDLE and d.lasers(0, d.t) == {False}


def test_a_scan_that_never_finds_the_beam_fails_and_retries_wider_then_gives_up():
    """No answer: FAILED at the end of the spiral (+40 s), retry after 20 s in PRE_POINTING
    with the attempt incremented and a cone cone_growth wider (whose spiral takes longer and
    reaches its edge); after max_attempts it stays FAILED, dark, with the reason: it never
    hangs in SCANNING."""
    ap = A.AcqParams.from_params(params())
    d = Driver(A.LinkEnd(ap, 0, 1, 1))
    cone = ap.cone_rad
    for attempt in range(1, ap.max_attempts + 1):
        assert d.end.state == A.PRE_POINTING or attempt == 1
        assert d.end.attempt == attempt and d.end.cone == pytest.approx(cone, rel=1e-14)
        d.run(ap.settle_s + 1.0, err=1e-7, until=A.SCANNING)
        t_scan = d.entered(A.SCANNING)[-1]
        # the whole scan: nothing seen
        d.run(ap.scan_duration(cone) + 60.0, until=A.FAILED)
        t_fail = d.entered(A.FAILED)[-1]
        assert t_fail - t_scan == pytest.approx(ap.scan_duration(cone) + 40.0, abs=1.5 * DT)
        # the spiral reaches the edge of this attempt's cone (wider on a retry), not beyond
        assert d.scan_radius(t_scan, t_fail) == pytest.approx(cone, rel=1e-12)
        assert d.lasers(t_scan, t_fail) == {True}
        why = d.end.reason
        assert 'spiral' in why and f'{cone * 1e6:.1f} µrad' in why
        if attempt < ap.max_attempts:
            assert f'retry {attempt + 1} of {ap.max_attempts} follows' in why
            d.run(25.0, until=A.PRE_POINTING)
            assert d.end.state == A.PRE_POINTING
            assert d.entered(A.PRE_POINTING)[-1] - t_fail == pytest.approx(20.0, abs=1.5 * DT)
            cone *= ap.cone_growth
        else:
            assert 'no retry left' in why
    d.run(3000.0)
    assert d.end.state == A.FAILED and d.end.attempt == ap.max_attempts
    assert d.lasers(d.entered(A.FAILED)[-1], d.t) == {False}
    states = [s for _, s, _ in d.end.history]
    assert states.count(A.FAILED) == ap.max_attempts and states.count(A.SCANNING) == ap.max_attempts


def test_a_receiver_that_never_sees_a_beam_times_out_and_retries():
    ap = A.AcqParams.from_params(params())
    d = Driver(A.LinkEnd(ap, 1, 2, 1))
    d.run(ap.settle_s + 1.0, until=A.STARING)
    t_st = d.entered(A.STARING)[-1]
    d.run(ap.stare_timeout_s + 10.0, until=A.FAILED)
    assert d.end.state == A.FAILED
    assert d.entered(A.FAILED)[-1] - t_st == pytest.approx(ap.stare_timeout_s, abs=1.5 * DT)
    assert f'no beam within {ap.stare_timeout_s:.0f} s' in d.end.reason
    d.run(25.0, until=A.PRE_POINTING)
    assert d.end.state == A.PRE_POINTING and d.end.attempt == 2
    d.run(ap.settle_s + 1.0, until=A.STARING)
    assert d.end.state == A.STARING                           # staring again, not stuck


@pytest.mark.parametrize('stage', ['CCD_ALIGN', 'ROUGH'])
def test_the_alignment_stages_time_out_instead_of_hanging(stage):
    """CCD_ALIGN that never aligns: FAILED after stare_timeout_s; ROUGH whose QPD never sees
    the beam: FAILED after qpd_wait_s + 10 rough periods."""
    ap = A.AcqParams.from_params(params())
    d = Driver(A.LinkEnd(ap, 1, 2, 1))
    d.run(ap.settle_s + 1.0, until=A.STARING)
    if stage == 'CCD_ALIGN':
        d.run(1.0, ccd=(1e-6, 0.0), offset=(0.0, 0.0), until=A.CCD_ALIGN)
        t0 = d.t - DT
        d.run(ap.stare_timeout_s + 10.0, err=1e-6, ccd=(1e-6, 0.0), offset=(0.0, 0.0),
              until=A.FAILED)
        limit = ap.stare_timeout_s
        assert 'could not align' in d.end.reason
    else:
        d.run(ap.align_s + 1.0, ccd=(1e-8, 0.0), offset=(0.0, 0.0), until=A.ROUGH)
        t0 = d.entered(A.ROUGH)[-1]
        d.run(ap.qpd_wait_s + 10 * ap.rough_period_s + 10.0, ccd=(1e-8, 0.0), offset=(0.0, 0.0),
              until=A.FAILED)
        limit = ap.qpd_wait_s + 10 * ap.rough_period_s
        assert 'QPD never saw' in d.end.reason
    assert d.end.state == A.FAILED
    assert d.entered(A.FAILED)[-1] - t0 == pytest.approx(limit, abs=1.5 * DT)


def test_laser_by_state():
    """IDLE, PRE_POINTING, STARING, FAILED dark; SCANNING, FINE, TRACKING lit; CCD_ALIGN
    lit only for an answering receiver; ROUGH alternating, the two ends in opposition."""
    ap = A.AcqParams.from_params(params())
    tx, rx = A.LinkEnd(ap, 0, 1, 1), A.LinkEnd(ap, 1, 2, 1)
    for end in (tx, rx):
        end.answering = False
        for s, on in ((A.IDLE, False), (A.PRE_POINTING, False), (A.STARING, False),
                      (A.FAILED, False), (A.SCANNING, True), (A.FINE, True), (A.TRACKING, True),
                      (A.CCD_ALIGN, False)):
            end.state, end.t_state = s, 0.0
            assert end.laser_on(5.0) is on, (end.role, A.NAMES[s])
        end.state, end.t_state = A.ROUGH, 100.0
        half = ap.rough_period_s / 2
        pattern = [end.laser_on(100.0 + half * (i + 0.5)) for i in range(6)]
        first = end.role == A.RECEIVER
        assert pattern == [first, not first] * 3
    rx.state, rx.answering = A.CCD_ALIGN, True
    tx.state, tx.answering = A.CCD_ALIGN, True
    assert rx.laser_on(0.0) and not tx.laser_on(0.0)


def test_a_short_qpd_dropout_does_not_drop_an_established_link():
    """qpd_wait_s (25 s, > the round trip) is the grace for the QPD: a dropout of one sample
    long after the link is established must not leave TRACKING."""
    ap = A.AcqParams.from_params(params())
    d = Driver(A.LinkEnd(ap, 1, 2, 1))
    d.run(ap.settle_s + 1.0, until=A.STARING)
    d.run(ap.align_s + 1.0, ccd=(1e-8, 0.0), qpd=(1e-8, 0.0), offset=(0.0, 0.0), until=A.FINE)
    d.run(ap.fine_s + 1.0, ccd=(1e-8, 0.0), qpd=(1e-8, 0.0), offset=(0.0, 0.0), until=A.TRACKING)
    d.run(100.0, ccd=(1e-8, 0.0), qpd=(1e-8, 0.0), offset=(0.0, 0.0))
    assert d.end.state == A.TRACKING
    d.run(DT, ccd=(1e-8, 0.0), offset=(0.0, 0.0))              # one sample without the QPD
    d.run(10.0, ccd=(1e-8, 0.0), qpd=(1e-8, 0.0), offset=(0.0, 0.0))
    assert d.end.state == A.TRACKING, A.NAMES[d.end.state]


# ----------------------------------------------------------------------------- navigation module
def ideal_follower(sc, n_steps, beam_from=None, overrides=None):
    """Run the navigation module of ``sc`` (acquisition on, raw star tracker) against an
    ideal plant that follows the reference: the attitude and MOSA2 angle at step k are the
    reference of step k-1, read exactly by the star tracker and the MOSA angle sensor.
    ``beam_from``: (bench, t0) a remote beam arriving along the ephemeris direction of that
    bench from t0 on, seen by the CCD and QPD with the angles of arrival of the true
    attitude (eq 15, computed here). Yields per step (t, nav record, module, axes in
    inertial of bench 1 and 2, ephemeris directions, aoa of the beam or None)."""
    from gw_dynamics.models import geometry as G
    from gw_dynamics.framework import quaternion as Q
    from gw_dynamics.bag.codec import codec_for
    from gw_dynamics.framework.module import RunInfo, quat
    from gw_dynamics.models.orbits.core import ephemeris_for
    from gw_navigation.guidance import Guidance
    from gw_navigation.navigation_module import NavigationModule

    over = {'navigation.acquisition.enabled': True, 'navigation.estimator': 'star_tracker',
            'sim.duration_s': n_steps * DT + 20.0}
    over.update(overrides or {})
    p = load_node_params(config_files(), f'/sc_{"abc"[sc]}/navigation', over)
    run = RunInfo(p)
    eph = ephemeris_for(p, run.clock, 'onboard.orbit')
    nav = NavigationModule(p, sc, run, ephemeris=eph)
    truth = Guidance(sc, eph, 10.0)            # the ephemeris directions ("truth": the ground's
                                               # ephemeris is the true orbit at nominal)
    codec = codec_for('gw_msgs/SensorFrame')
    ref0 = truth.reference(0.0)
    q_true, a_true = ref0['q'], ref0['alpha']
    x = np.array([1.0, 0.0, 0.0])
    for k in range(n_steps):
        t = k * DT
        fr = codec.template('J2000')[0]
        fr['step'] = k
        st = fr['star_tracker']
        st['q_bi_meas'] = (q_true[1], q_true[2], q_true[3], q_true[0])
        st['valid'], st['sigma_rad'] = True, 6.27e-6
        fr['grs']['valid'] = True
        fr['mosa_angle']['alpha_mosa2_rad'], fr['mosa_angle']['valid'] = a_true, True
        v = truth.reference(t)['v']
        aoa = None
        if beam_from is not None and t >= beam_from[1]:
            b = beam_from[0]
            v_t = G.r_b_t(b, a_true if b == 2 else 0.0).T @ Q.dcm(q_true).T @ v[b - 1]
            aoa = (-v_t[1] / v_t[0], v_t[2] / v_t[0])
            for part in ('ccd', 'qpd'):
                fr[part]['detected'][b - 1] = True
                fr[part]['lambda_rad'][b - 1], fr[part]['eta_rad'][b - 1] = aoa
        m = nav.step(k, {'sensors': fr, 'cmd': None})['nav'][0]
        q_true = quat(m['q_bi_ref'])
        a_true = float(m['alpha_mosa2_ref_rad'])
        r = Q.dcm(q_true)
        axes = (r @ G.r_b_t(1) @ x, r @ G.r_b_t(2, a_true) @ x)
        yield t, m, nav, axes, v, aoa


def test_the_scan_the_navigation_module_commands_covers_the_cone():
    """What the transmitter is actually pointed along: A1 (first transmitter) in the
    navigation module with an ideal follower; its bench-1 axis, relative to the
    ground-navigation direction (the ephemeris direction + its ground error), over the
    whole scan, must cover the uncertainty cone with no point further than one divergence
    from it (as the spiral it is given does, test above)."""
    path, ground = [], None
    ap0 = A.AcqParams.from_params(params())
    # pre-pointing (~340 s) + the whole spiral + 40 s, until FAILED
    for t, m, nav, axes, v, _ in ideal_follower(0, int((400.0 + ap0.scan_duration(ap0.cone_rad) + 80.0) / DT)):
        end = nav.acq[0]
        if end.state == A.FAILED:
            break
        if end.state != A.SCANNING:
            continue
        e_z = np.cross(v[1], v[0])
        e_z /= np.linalg.norm(e_z)
        u, w = A.tangent_basis(v[0], e_z)
        path.append(((axes[0] - v[0]) @ u, (axes[0] - v[0]) @ w))
        ground = end.ground_err
    ap = end.p
    # nobody answered: the whole first spiral ran, until the end of the scan
    assert [s for _, s, _ in end.history] == [A.PRE_POINTING, A.SCANNING, A.FAILED]
    path = np.array(path) - ground
    d, _ = cKDTree(path).query(cone_grid(ap.cone_rad, 0.1e-6))
    theta = divergence(params())
    assert np.hypot(path[:, 0], path[:, 1]).max() > 0.99 * ap.cone_rad
    assert d.max() < theta, d.max() / theta


def test_an_established_link_stays_tracking_while_the_next_arm_is_acquired():
    """Spacecraft B: B2 acquires A-B on synthetic CCD/QPD angles of arrival (the beam from A
    along the ephemeris direction, from t = 30 s); once B2 tracks, B1 starts B-C
    (pre-pointing, then the spiral, which turns the whole spacecraft). B2 must stay
    TRACKING with its laser on and its axis on A's beam."""
    states, lasers, aoa, off1 = [], [], [], []
    t_end = 400.0
    for t, m, nav, axes, v, a in ideal_follower(1, int(t_end / DT), beam_from=(2, 30.0)):
        states.append(tuple(int(x) for x in m['link_state']))
        lasers.append(tuple(bool(x) for x in m['laser_cmd']))
        aoa.append(math.hypot(*a) if a is not None else np.nan)
        off1.append(math.atan2(np.linalg.norm(np.cross(v[0], axes[0])), v[0] @ axes[0]))
    states, lasers, aoa, off1 = np.array(states), np.array(lasers), np.array(aoa), np.array(off1)
    b1, b2 = nav.acq
    assert [s for _, s, _ in b2.history] == [A.PRE_POINTING, A.STARING, A.CCD_ALIGN, A.FINE,
                                             A.TRACKING]
    t_track = b2.history[-1][0]
    assert t_track < 120.0
    after = np.arange(len(states)) * DT > t_track
    assert np.all(states[after, 1] == A.TRACKING) and np.all(lasers[after, 1])
    # B1 started B-C once B2 tracked, and is scanning by the end
    assert [s for _, s, _ in b1.history] == [A.PRE_POINTING, A.SCANNING]
    assert b1.history[0][0] == pytest.approx(t_track + DT, abs=1e-9)
    t_scan = b1.history[1][0]
    assert t_end - t_scan > 100.0 and np.all(lasers[-100:, 0])
    # the spacecraft really turns for B1's scan: bench 1's axis leaves its ground-navigation
    # direction by microradians ...
    k_scan = int(round(t_scan / DT))
    assert off1[k_scan:].max() > 1e-6 + np.linalg.norm(b1.ground_err)
    # ... while bench 2 stayed pointed on the incoming beam: its angle of arrival (what its
    # QPD reads) stays below half the fine threshold (measured ~3e-8: the one-step lag of
    # the ideal follower, ~2e-8 rad of constellation motion, plus what remains of the
    # smoothing of its CCD offset), so the link's own criterion keeps it TRACKING
    assert aoa[k_scan:].max() < 0.5 * b2.p.fine_rad, aoa[k_scan:].max()
