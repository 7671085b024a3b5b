"""Sensor models (eqs 4-7, 15) and the sensors module against independent predictions.

The references here are written independently of gw_dynamics.models.sensors.core / geometry /
quaternion: a Hamilton product, a rotation by a quaternion and the MOSA frames are re-built
from their definitions (docstring of gw_dynamics.models.geometry: T1 at +30 deg about z_b, T2 at
-30 deg + alpha), noise statistics are compared with textbook Gaussian / white-noise results
(mean |x| = sigma sqrt(2/pi); one-sided PSD 2 sigma^2 / fs) estimated with scipy's Welch.
All streams are seeded; no timing assertions.
"""
import dataclasses
import math

import numpy as np
import pytest
from scipy.signal import welch

from gw_dynamics.bag.codec import codec_for
from gw_dynamics.bag.msgdefs import MsgRegistry
from gw_dynamics.framework import quaternion as Q
from gw_dynamics.framework.module import RunInfo
from gw_dynamics.framework.params import ConfigError, load_node_params
from gw_dynamics.framework.seeds import stream
from gw_dynamics.runner.spec import config_files
from gw_dynamics.models.sensors.core import (AoaParams, AoaSensor, GrsParams, GrsReadout,
                                             MosaAngleSensor, PaamSensor, StarTracker,
                                             StarTrackerParams, white_sigma)
from gw_dynamics.models.sensors.module import SensorsModule

FS = 10.0                      # sim.step_ns = 0.1 s (reference paper Table 1)
SEED = 1
AU = 1.495978707e11


def params(overrides=None):
    return load_node_params(config_files(), '/sc_a/sensors', overrides or {})


P0 = params()                  # the configured parameters (read once)


def near(x, rel):
    """pytest.approx with a relative tolerance only (its default absolute 1e-12 would swamp the
    small physical values compared here)."""
    return pytest.approx(x, rel=rel, abs=0.0)


# ------------------------------------------------------------------ independent references
def hamilton(p, q):
    """Hamilton product p (x) q, scalar first (written from the definition)."""
    pw, pv = p[0], np.asarray(p[1:], dtype=float)
    qw, qv = q[0], np.asarray(q[1:], dtype=float)
    return np.concatenate([[pw * qw - pv @ qv], pw * qv + qw * pv + np.cross(pv, qv)])


def axis_angle(axis, angle):
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    return np.concatenate([[math.cos(angle / 2)], math.sin(angle / 2) * a])


def rot(q, v):
    """q (x) [0, v] (x) q*: b-coordinates -> i-coordinates for q = q_bi."""
    w, u = q[0], np.asarray(q[1:], dtype=float)
    t = 2.0 * np.cross(u, v)
    return np.asarray(v, dtype=float) + w * t + np.cross(u, t)


def random_quaternion(rng):
    q = rng.normal(size=4)
    return q / np.linalg.norm(q)


def small_rotvec(q_ref, q):
    """Body-frame rotation vector of q_ref* (x) q for small angles (|e| < 1e-3: error of the
    2 sin(a/2) approximation < a^3/24, i.e. < 1e-7 relative)."""
    d = hamilton(np.array([q_ref[0], *(-np.asarray(q_ref[1:]))]), q)
    return 2.0 * math.copysign(1.0, d[0]) * d[1:]


def mosa_axes_b(bench, alpha):
    """Columns x_T, y_T, z_T of a MOSA frame in body coordinates (geometry.py docstring)."""
    ang = math.pi / 6 if bench == 1 else -math.pi / 6 + alpha
    c, s = math.cos(ang), math.sin(ang)
    return np.array([c, s, 0.0]), np.array([-s, c, 0.0]), np.array([0.0, 0.0, 1.0])


def beam_from(lam, eta, q_bi, bench, alpha):
    """Inertial unit vector towards the apparent source of a beam whose AoA is (lam, eta):
    eq 15, the reversed incident beam is [1, -lam, eta] in T_bench."""
    x, y, z = mosa_axes_b(bench, alpha)
    d_b = x - lam * y + eta * z
    return rot(q_bi, d_b / np.linalg.norm(d_b))


def attitude_with_boresight(bore_b, bore_i, roll):
    """A q_bi that maps the body boresight bore_b onto the inertial bore_i (plus a roll)."""
    bore_b = bore_b / np.linalg.norm(bore_b)
    bore_i = bore_i / np.linalg.norm(bore_i)
    q_roll = axis_angle(bore_b, roll)
    ax = np.cross(bore_b, bore_i)
    ang = math.atan2(np.linalg.norm(ax), bore_b @ bore_i)
    q_al = axis_angle(ax, ang) if np.linalg.norm(ax) > 1e-12 else np.array([1.0, 0, 0, 0])
    q = hamilton(q_al, q_roll)
    assert np.linalg.norm(rot(q, bore_b) - bore_i) < 1e-12
    return q


def unit_perp(v, rng):
    p = np.cross(v, rng.normal(size=3))
    return p / np.linalg.norm(p)


def psd_stats(x, fs):
    """(mean one-sided PSD over the interior bins, mean over the lowest quarter, over the
    highest quarter) of a white-looking series."""
    f, s = welch(x, fs=fs, nperseg=512)
    inner = s[1:-1]
    q = len(inner) // 4
    return inner.mean(), inner[:q].mean(), inner[-q:].mean()


# ================================================================== star tracker (eqs 4-5)
ST_N = 32_768


@pytest.fixture(scope='module')
def st_params():
    return StarTrackerParams.from_params(P0)


@pytest.fixture(scope='module')
def st_errors(st_params):
    """ST_N body-frame error vectors of the configured tracker on a fixed attitude, with the
    Sun well outside the exclusion cone."""
    rng = np.random.default_rng(11)
    q = random_quaternion(rng)
    bore_i = rot(q, st_params.boresight_b)
    sun = -bore_i                                  # Sun behind the tracker: always valid
    st = StarTracker(st_params)
    st.reset(SEED, 0)
    qm = np.empty((ST_N, 4))
    for k in range(ST_N):
        q_m, valid, status = st.measure(q, sun)
        assert valid and status == 0
        qm[k] = q_m
    # q* (x) q_m for all samples at once (vector part of the Hamilton product)
    w, u = q[0], -q[1:]
    vec = w * qm[:, 1:] + qm[:, :1] * u + np.cross(u, qm[:, 1:])
    sw = np.sign(w * qm[:, 0] - qm[:, 1:] @ u)
    errs = 2.0 * sw[:, None] * vec
    np.testing.assert_allclose(errs[:5], [small_rotvec(q, x) for x in qm[:5]], rtol=1e-12)
    return errs, np.linalg.norm(qm, axis=1)


def test_star_tracker_measurement_is_truth_times_noise_quaternion(st_params):
    """Eq 4: Q_m = Q (x) Q_n, with Q_n the rotation by the white body-frame noise vector drawn
    from the tracker's own stream (seeds.stream(seed, sc, 'star_tracker'), 3 normals of
    sigma per step). The opposite order Q_n (x) Q (noise in the inertial frame) is excluded."""
    rng = np.random.default_rng(3)
    q = random_quaternion(rng)
    st = StarTracker(st_params)
    st.reset(SEED, 0)
    ref = stream(SEED, 0, 'star_tracker')
    for _ in range(50):
        q_m, valid, _ = st.measure(q, -rot(q, st_params.boresight_b))
        eta = ref.normal(0.0, st_params.sigma_rad, 3)
        q_n = axis_angle(eta, np.linalg.norm(eta))
        exp = hamilton(q, q_n)
        assert valid
        # both unit quaternions of the same rotation up to sign; rounding ~1e-16
        assert min(np.linalg.norm(q_m - exp), np.linalg.norm(q_m + exp)) < 1e-13
        wrong = hamilton(q_n, q)
        # a random attitude turns the noise axis by O(1) rad: the two orders differ by ~|eta|/2
        assert min(np.linalg.norm(q_m - wrong), np.linalg.norm(q_m + wrong)) > 1e-7


def test_star_tracker_mean_abs_error_matches_table_2(st_errors, st_params):
    """Reference paper Table 2: e_m = 4.99 / 5.02 / 5.01 µrad per axis. For Gaussian noise
    mean|x| = sigma sqrt(2/pi) and std(|x|) = sigma sqrt(1 - 2/pi), so the estimate over N
    samples has a relative standard error sqrt(pi/2 - 1)/sqrt(N) = 0.42 % for N = 32768; we
    allow 4 standard errors (1.7 %), which also contains the paper's three values."""
    errs, _ = st_errors
    mean_abs = np.abs(errs).mean(axis=0)
    tol = 4 * math.sqrt(math.pi / 2 - 1) / math.sqrt(ST_N)
    np.testing.assert_allclose(mean_abs, 5.0e-6, rtol=tol)
    for paper in (4.99e-6, 5.02e-6, 5.01e-6):
        assert abs(paper / 5.0e-6 - 1) < tol


def test_star_tracker_sigma_and_unbiased(st_errors, st_params):
    """Per-axis std = the reported sigma_rad = e_m sqrt(pi/2) = 6.2666 µrad (the "1-sigma" of
    Table 1's 15 µrad is then ~2.4 sigma). Sample std has relative standard error
    1/sqrt(2N) = 0.39 %: 4 of them = 1.6 %. Means: |mean| < 4 sigma/sqrt(N). Axes are
    independent: |corr| < 4/sqrt(N)."""
    errs, _ = st_errors
    assert st_params.sigma_rad == near(6.26657e-6, 1e-5)
    np.testing.assert_allclose(errs.std(axis=0), st_params.sigma_rad, rtol=4 / math.sqrt(2 * ST_N))
    assert np.all(np.abs(errs.mean(axis=0)) < 4 * st_params.sigma_rad / math.sqrt(ST_N))
    c = np.corrcoef(errs.T)
    assert np.all(np.abs(c[np.triu_indices(3, 1)]) < 4 / math.sqrt(ST_N))


def test_star_tracker_noise_is_white(st_errors, st_params):
    """Welch one-sided PSD (nperseg 512, ~127 averaged segments) of each axis: the level over
    all interior bins is 2 sigma^2 / fs (the estimate's spread is ~1 %, we allow 6 %), and the
    lowest and highest quarters of the band agree within 15 % (each quarter mean has ~2 %
    spread: ~6 standard errors). Lag-1 autocorrelation |r1| < 4/sqrt(N)."""
    errs, _ = st_errors
    sig = st_params.sigma_rad
    for ax in range(3):
        level, low, high = psd_stats(errs[:, ax], FS)
        assert level == near(2 * sig**2 / FS, 0.06)
        assert low / high == pytest.approx(1.0, abs=0.15)
        x = errs[:, ax] - errs[:, ax].mean()
        assert abs(x[1:] @ x[:-1] / (x @ x)) < 4 / math.sqrt(ST_N)


def test_star_tracker_output_is_unit_quaternion(st_errors):
    _, norms = st_errors
    assert np.all(np.abs(norms - 1.0) < 1e-12)


@pytest.mark.parametrize('which', ['sun', 'body'])
def test_star_tracker_exclusion_boundary(st_params, which):
    """Boresight at exclusion - eps from the Sun (or a bright body): invalid, identity, status
    SUN (1) / BODY (2) as in gw_msgs/StarTracker; at exclusion + eps: valid, OK. eps = 1e-6
    rad is far above the ~1e-15 rad rounding of the angle at 30 / 15 deg."""
    rng = np.random.default_rng(5 if which == 'sun' else 6)
    excl = st_params.sun_exclusion_rad if which == 'sun' else st_params.body_exclusion_rad
    assert excl == near(math.radians(30.0 if which == 'sun' else 15.0), 1e-12)
    st = StarTracker(st_params)
    st.reset(SEED, 0)
    for _ in range(5):
        src = rng.normal(size=3)
        src /= np.linalg.norm(src)
        p = unit_perp(src, rng)
        for eps, inside in ((-1e-6, True), (1e-6, False)):
            a = excl + eps
            bore_i = math.cos(a) * src + math.sin(a) * p
            q = attitude_with_boresight(st_params.boresight_b, bore_i, rng.uniform(0, 2 * math.pi))
            # the other source far away (opposite the boresight): only one cone is tested
            if which == 'sun':
                q_m, valid, status = st.measure(q, src, [-bore_i])
            else:
                q_m, valid, status = st.measure(q, -bore_i, [-bore_i, src])
            if inside:
                assert not valid and status == (1 if which == 'sun' else 2)
                np.testing.assert_array_equal(q_m, [1.0, 0.0, 0.0, 0.0])
            else:
                assert valid and status == 0
                assert np.linalg.norm(small_rotvec(q, q_m)) < 10 * st_params.sigma_rad


def test_star_tracker_status_codes_match_the_message():
    d = MsgRegistry().get('gw_msgs/StarTracker').constants
    assert int(d['STATUS_OK']) == StarTracker.STATUS_OK == 0
    assert int(d['STATUS_SUN_EXCLUSION']) == StarTracker.STATUS_SUN
    assert int(d['STATUS_BODY_EXCLUSION']) == StarTracker.STATUS_BODY


def test_star_tracker_noise_stream_does_not_depend_on_validity(st_params):
    """A tracker that was blinded by the Sun at step 0 gives, from step 1 on, exactly the
    measurements of one that was not (the noise is drawn every step)."""
    rng = np.random.default_rng(9)
    q = random_quaternion(rng)
    bore_i = rot(q, st_params.boresight_b)
    a, b = StarTracker(st_params), StarTracker(st_params)
    a.reset(SEED, 1)
    b.reset(SEED, 1)
    assert not a.measure(q, bore_i)[1]
    assert b.measure(q, -bore_i)[1]
    for _ in range(5):
        np.testing.assert_array_equal(a.measure(q, -bore_i)[0], b.measure(q, -bore_i)[0])


def test_star_tracker_field_of_view():
    """Table 1's 17.5 x 13.5 deg field: a bright body just inside a corner of the field blinds
    the tracker (the exclusion cone contains the field), and a configuration whose exclusion
    cone would not contain the field is refused."""
    stp = StarTrackerParams.from_params(params())
    tx, ty = math.tan(math.radians(17.5 / 2)), math.tan(math.radians(13.5 / 2))
    assert stp.fov_half_diagonal_rad == pytest.approx(math.atan(math.hypot(tx, ty)), rel=1e-12)
    st = StarTracker(stp)
    st.reset(1, 0)
    # boresight z_b, identity attitude: a direction at 0.99 of each half-width, in the corner
    b = stp.boresight_b
    assert np.allclose(b, [0, 0, 1])
    corner = np.array([0.99 * tx, 0.99 * ty, 1.0])
    corner /= np.linalg.norm(corner)
    _, valid, status = st.measure(Q.IDENTITY.copy(), np.array([0.0, 0.0, -1.0]), [corner])
    assert not valid and status == StarTracker.STATUS_BODY
    with pytest.raises(ConfigError, match='field of view'):
        StarTrackerParams.from_params(params({'sensors.star_tracker.body_exclusion_deg': 10.0}))
    with pytest.raises(ConfigError, match='fov_deg'):
        StarTrackerParams.from_params(params({'sensors.star_tracker.fov_deg': [0.0, 13.5]}))


def test_star_tracker_rejects_bad_config():
    with pytest.raises(ConfigError):
        StarTrackerParams.from_params(params({'sensors.star_tracker.boresight_b': [0.0, 0.0, 0.0]}))
    with pytest.raises(ConfigError):     # 0 is a noiseless tracker (the error budget's)
        StarTrackerParams.from_params(params({'sensors.star_tracker.mean_abs_error_rad': -1e-6}))
    with pytest.raises(ConfigError):
        StarTrackerParams.from_params(params({'sensors.star_tracker.sun_exclusion_deg': 200.0}))


# ================================================================== white noise, GRS (eq 6)
def test_white_sigma_gives_the_asd_by_definition():
    """white_sigma(asd, fs) must be the per-sample std of white noise whose one-sided ASD is
    asd: generate N(0, white_sigma) samples, estimate the ASD with Welch and compare (the
    PSD level estimate has ~1 % spread for 65536 samples; 4 % on the PSD = 2 % on the ASD)."""
    rng = np.random.default_rng(21)
    for asd, fs in ((1.0e-7, 10.0), (3.0e-9, 1.0), (2.0, 100.0)):
        x = rng.normal(0.0, white_sigma(asd, fs), 65_536)
        level, _, _ = psd_stats(x, fs)
        assert math.sqrt(level) == near(asd, 0.02)
    assert white_sigma(1.0e-7, 10.0) == near(2.2360680e-7, 1e-7)   # 1e-7 sqrt(5)


GRS_N = 32_768


@pytest.fixture(scope='module', params=['configured', 'per_axis'])
def grs_noise(request):
    """GRS readout errors (N, 12) on a non-zero true pose: with the configured white levels,
    and with distinct per-axis levels (to catch a mixed-up axis or position/angle order); the
    low-frequency tail off (its shape: test_grs_readout_has_the_fig3_low_frequency_tail)."""
    if request.param == 'configured':
        gp = dataclasses.replace(GrsParams.from_params(P0), corner_hz=0.0, low_slope=0)
    else:
        gp = GrsParams(pos_asd_m=np.array([1.0e-9, 2.0e-9, 3.0e-9]),
                       ang_asd_rad=np.array([1.0e-7, 2.0e-7, 4.0e-7]))
    g = GrsReadout(gp, FS)
    g.reset(SEED, 2)
    pose = np.array([[1e-8, -5e-9, 2e-9, 1e-7, -1e-7, 5e-8],
                     [-3e-9, 4e-9, 1e-9, 0.0, 5e-8, -1e-7]])
    out = np.empty((GRS_N, 2, 6))
    for k in range(GRS_N):
        out[k] = g.measure(pose)
    return gp, (out - pose).reshape(GRS_N, 12)


def test_grs_readout_asd_per_channel_and_unbiased(grs_noise):
    """Each of the 12 channels (TM1 x y z, phi about x y z, then TM2) has the ASD of its axis
    (configured: 1.8 nm/rtHz and 100 nrad/rtHz): Welch level within 6 % on the PSD = 3 % on
    the ASD (~1 % spread), white (lowest vs highest quarter of the band within 15 %), unbiased
    (|mean| < 4 sigma/sqrt(N)) and independent of the others (|corr| < 5/sqrt(N), 66 pairs)."""
    gp, e = grs_noise
    asd = np.concatenate([gp.pos_asd_m, gp.ang_asd_rad] * 2)
    for ch in range(12):
        level, low, high = psd_stats(e[:, ch], FS)
        assert math.sqrt(level) == near(asd[ch], 0.03), ch
        assert low / high == pytest.approx(1.0, abs=0.15), ch
        sig = asd[ch] * math.sqrt(FS / 2)
        assert abs(e[:, ch].mean()) < 4 * sig / math.sqrt(GRS_N), ch
    c = np.corrcoef(e.T)
    assert np.all(np.abs(c[np.triu_indices(12, 1)]) < 5 / math.sqrt(GRS_N))


@pytest.mark.parametrize('slope', [1, 2])
def test_grs_readout_has_the_fig3_low_frequency_tail(slope):
    """Fig. 3 / LPF: white at A above f_c = 1 mHz, rising as (f_c/f)^n below: the readout
    error is white noise plus a shaped low-frequency part carried from step to step. n = 1: a
    random walk of increments s1 = A 2 pi f_c / sqrt(2 fs), whose one-sided PSD is
    2 s1^2 fs / (2 pi f)^2 = A^2 (f_c/f)^2; n = 2: an integrated random walk of rate increments
    s2 = A (2 pi f_c)^2 sqrt(dt/2), PSD 2 s2^2 fs / dt^2 / (2 pi f)^4 = A^2 (f_c/f)^4. Checked
    on 2^16 steps, 12 channels: the increments' spread within 2 % of s1 (s2), uncorrelated
    from step to step; what remains of the readout error once the shaped part is taken out
    is white at A (Welch level within 4 %, no low-frequency excess); the same seed gives the
    same readout."""
    gp = dataclasses.replace(GrsParams.from_params(P0), low_slope=slope)
    g = GrsReadout(gp, FS)
    g.reset(SEED, 1)
    n = 2 ** 16
    a = np.concatenate([gp.pos_asd_m, gp.ang_asd_rad] * 2)
    e = np.empty((n, 12))
    shaped = np.empty((n + 1, 12))
    rate = np.empty((n + 1, 12))
    zero = np.zeros((2, 6))
    shaped[0], rate[0] = g.drift.reshape(12), g.rate.reshape(12)
    for k in range(n):
        e[k] = g.measure(zero).reshape(12)
        shaped[k + 1], rate[k + 1] = g.drift.reshape(12), g.rate.reshape(12)
    w, dt = 2 * math.pi * gp.corner_hz, 1.0 / FS
    if slope == 1:
        inc, sig = np.diff(shaped, axis=0) / a, w / math.sqrt(2 * FS)
    else:
        np.testing.assert_allclose(np.diff(shaped, axis=0), rate[:-1] * dt, rtol=0,
                                   atol=1e-12 * np.abs(shaped).max())
        inc, sig = np.diff(rate, axis=0) / a, w * w * math.sqrt(dt / 2)
    assert inc.std() == pytest.approx(sig, rel=0.02)
    assert abs(np.corrcoef(inc[1:].ravel(), inc[:-1].ravel())[0, 1]) < 4 / math.sqrt(inc.size)
    white = (e - shaped[:-1]) / a                      # the sample used the state before the step
    f, p = welch(white, fs=FS, nperseg=2 ** 12, axis=0)
    p = p.mean(axis=1)
    assert p[1:].mean() == pytest.approx(1.0, rel=0.04)
    assert p[1:4].mean() == pytest.approx(1.0, rel=0.15)
    # the shaped part is what the readout has at low frequency: below the corner (0.15-0.9
    # mHz bins of the 6500 s record) its PSD follows (f_c/f)^(2 n) times the white level, far
    # above the white floor (for n = 2 a finite record's estimate leaks power from still lower
    # frequencies into these bins: checked as a lower bound)
    f, p = welch(shaped[:-1] / a, fs=FS, nperseg=n, detrend='linear', axis=0)
    low = (f > 0) & (f < gp.corner_hz)
    model = (gp.corner_hz / f[low]) ** (2 * slope)
    ratio = p[low].mean(axis=1) / model
    assert low.sum() >= 5 and model[0] > 20
    if slope == 1:
        assert np.all((ratio > 0.4) & (ratio < 2.5)), ratio
    else:
        assert np.all(ratio > 0.5), ratio
    g2 = GrsReadout(gp, FS)
    g2.reset(SEED, 1)
    np.testing.assert_array_equal([g2.measure(zero).reshape(12) for _ in range(50)], e[:50])
    np.testing.assert_allclose(gp.asd([1e-4])[:, 0], a * math.sqrt(1 + 10.0 ** (2 * slope)))


def test_grs_and_mosa_configured_levels():
    """Configured levels are of the orders the task and the reference paper's Fig. 3 give:
    position ~nm/rtHz, angle 100 nrad/rtHz; MOSA2 angle sensor 1e-7 rad/rtHz."""
    p = P0
    gp = GrsParams.from_params(p)
    assert np.all((gp.pos_asd_m >= 1e-9) & (gp.pos_asd_m < 1e-8))
    np.testing.assert_allclose(gp.ang_asd_rad, 1.0e-7)
    assert gp.corner_hz == 1.0e-3 and gp.low_slope == 1           # Fig. 3: white above 1 mHz
    assert p['sensors']['mosa_angle']['asd_rad'] == near(1.0e-7, 1e-12)
    with pytest.raises(ConfigError):     # 0 is a noiseless readout (the error budget's)
        GrsParams.from_params(params({'sensors.grs.position_asd_m': [1e-9, -1e-9, 1e-9]}))
    with pytest.raises(ConfigError):
        MosaAngleSensor(-1e-7, FS)


def test_paam_readback_noise_level_and_stream():
    """The PAAM readback: the angles set plus white noise of the configured ASD on each of
    the four axes (std asd sqrt(fs/2) within 4 standard errors, unbiased, the axes
    uncorrelated), from a stream of its own; a negative ASD is refused."""
    n = 16_384
    asd = P0['sensors']['paam']['asd_rad']
    m = PaamSensor(asd, FS)
    m.reset(SEED, 0)
    set_rad = np.array([2.0e-6, 1.7e-6, -3.0e-6, 0.0])
    e = np.array([m.measure(set_rad) for _ in range(n)]) - set_rad
    sigma = asd * math.sqrt(FS / 2)
    for i in range(4):
        assert e[:, i].std() == near(sigma, 4 / math.sqrt(2 * n))
        assert abs(e[:, i].mean()) < 4 * sigma / math.sqrt(n)
    c = np.corrcoef(e.T)[np.triu_indices(4, 1)]
    assert np.all(np.abs(c) < 4 / math.sqrt(n))
    level, _, _ = psd_stats(e[:, 0], FS)
    assert math.sqrt(level) == near(asd, 0.03)
    m2 = PaamSensor(asd, FS)
    m2.reset(SEED, 0)
    np.testing.assert_array_equal(m2.measure(set_rad) - set_rad, e[0])
    m2.reset(SEED, 1)
    assert np.all(m2.measure(set_rad) - set_rad != e[0])
    with pytest.raises(ConfigError, match='sensors.paam.asd_rad'):
        PaamSensor(-1e-9, FS)


def test_mosa_angle_sensor_noise_level():
    """Eq 7: alpha_m = alpha + white noise of the configured ASD: std = asd sqrt(fs/2)
    (4 standard errors 1/sqrt(2N) = 2.2 %), Welch ASD within 3 %, unbiased."""
    n = 16_384
    asd = P0['sensors']['mosa_angle']['asd_rad']
    m = MosaAngleSensor(asd, FS)
    m.reset(SEED, 0)
    alpha = 3.2e-3
    e = np.array([m.measure(alpha) for _ in range(n)]) - alpha
    assert e.std() == near(asd * math.sqrt(FS / 2), 4 / math.sqrt(2 * n))
    assert abs(e.mean()) < 4 * asd * math.sqrt(FS / 2) / math.sqrt(n)
    level, low, high = psd_stats(e, FS)
    assert math.sqrt(level) == near(asd, 0.03)
    assert low / high == pytest.approx(1.0, abs=0.2)      # 16384 samples: ratio spread ~3.5 %


# ================================================================== CCD / QPD (eq 15)
@pytest.fixture(scope='module')
def aoa_params():
    return {w: AoaParams.from_params(P0, w) for w in ('ccd', 'qpd')}


def strong_intensity(ap):
    """An intensity 100x the detection threshold."""
    return 100.0 * ap.threshold_w / ap.aperture_m2


@pytest.mark.parametrize('which', ['ccd', 'qpd'])
def test_aoa_matches_brute_force_geometry(aoa_params, which):
    """Beams built with known (lambda, eta) on both benches, random attitude and MOSA2 angle:
    the noiseless sensor returns them to rounding (1e-12 rad; the construction is exact)."""
    ap = dataclasses.replace(aoa_params[which], noise_rad=0.0)
    s = AoaSensor(ap, which)
    s.reset(SEED, 0)
    rng = np.random.default_rng(31)
    inten = strong_intensity(ap)
    for _ in range(40):
        q = random_quaternion(rng)
        alpha = rng.uniform(-0.02, 0.02)
        le = rng.uniform(-0.95, 0.95, (2, 2)) * ap.fov_half_rad
        beams = [(True, beam_from(le[i, 0], le[i, 1], q, i + 1, alpha), inten) for i in range(2)]
        det, lam, eta, pw = s.measure(q, alpha, beams)
        assert det == [True, True]
        np.testing.assert_allclose(lam, le[:, 0], rtol=0, atol=1e-12)
        np.testing.assert_allclose(eta, le[:, 1], rtol=0, atol=1e-12)
        # received power = intensity x telescope area pi (D/2)^2, D from the config
        d = P0['payload']['telescope_diameter_m']
        np.testing.assert_allclose(pw, inten * math.pi * (d / 2) ** 2, rtol=1e-12)


@pytest.mark.parametrize('which', ['ccd', 'qpd'])
def test_aoa_noise_level_and_unbiased(aoa_params, which):
    """With the configured noise: errors have std noise_rad per axis (N = 3000 per bench and
    axis: 4 standard errors 1/sqrt(2N) = 5.2 %) and zero mean (< 4 sigma/sqrt(N))."""
    ap = aoa_params[which]
    s = AoaSensor(ap, which)
    s.reset(SEED, 1)
    rng = np.random.default_rng(32)
    q = random_quaternion(rng)
    alpha = 0.004
    le = np.array([[0.3, -0.2], [-0.5, 0.6]]) * ap.fov_half_rad
    beams = [(True, beam_from(le[i, 0], le[i, 1], q, i + 1, alpha), strong_intensity(ap))
             for i in range(2)]
    n = 3000
    err = np.empty((n, 2, 2))
    for k in range(n):
        det, lam, eta, _ = s.measure(q, alpha, beams)
        assert det == [True, True]
        err[k] = np.stack([lam, eta], axis=1) - le
    e = err.reshape(n, 4)
    np.testing.assert_allclose(e.std(axis=0), ap.noise_rad, rtol=4 / math.sqrt(2 * n))
    assert np.all(np.abs(e.mean(axis=0)) < 4 * ap.noise_rad / math.sqrt(n))


@pytest.mark.parametrize('which', ['ccd', 'qpd'])
def test_aoa_no_signal_outside_fov_below_threshold_absent_or_behind(aoa_params, which):
    ap = aoa_params[which]
    s = AoaSensor(ap, which)
    s.reset(SEED, 0)
    rng = np.random.default_rng(33)
    q = random_quaternion(rng)
    alpha = -0.01
    fov = ap.fov_half_rad
    inten = strong_intensity(ap)
    other = (False, np.array([1.0, 0.0, 0.0]), 0.0)     # bench 2 dark in these checks

    def one(lam, eta, intensity=inten, present=True, reverse=False, bench=1):
        k = beam_from(lam, eta, q, bench, alpha) * (-1.0 if reverse else 1.0)
        beams = [(present, k, intensity), other] if bench == 1 else [other, (present, k, intensity)]
        det, l_, e_, pw = s.measure(q, alpha, beams)
        i = bench - 1
        assert not det[1 - i]
        return det[i], l_[i], e_[i], pw[i]

    for bench in (1, 2):
        # square FOV edge on each axis (1e-3 relative margin >> noise / fov <= 5e-4)
        for lam, eta in ((0.999 * fov, 0.0), (0.0, -0.999 * fov), (0.999 * fov, 0.999 * fov)):
            assert one(lam, eta, bench=bench)[0]
        for lam, eta in ((1.001 * fov, 0.0), (-1.001 * fov, 0.0), (0.0, 1.001 * fov),
                         (0.2 * fov, -1.001 * fov)):
            det, l_, e_, pw = one(lam, eta, bench=bench)
            assert not det and l_ == 0.0 and e_ == 0.0 and pw == 0.0
        # same (lambda, eta) ratio but coming from behind the telescope
        det, _, _, pw = one(0.1 * fov, 0.1 * fov, reverse=True, bench=bench)
        assert not det and pw == 0.0
        # threshold: received power = intensity x area
        thr_i = ap.threshold_w / ap.aperture_m2
        assert one(0.1 * fov, 0.0, intensity=1.01 * thr_i, bench=bench)[0]
        det, l_, _, pw = one(0.1 * fov, 0.0, intensity=0.99 * thr_i, bench=bench)
        assert not det and l_ == 0.0 and pw == near(0.99 * ap.threshold_w, 1e-12)
        # absent beam (laser off / not arriving), even if it would be in the FOV and bright
        det, l_, e_, pw = one(0.0, 0.0, present=False, bench=bench)
        assert not det and l_ == 0.0 and e_ == 0.0 and pw == 0.0


def test_ccd_is_wide_and_coarse_qpd_narrow_and_fine(aoa_params):
    """Reference paper sec 3.1: the CCD has the large FoV for acquisition, the QPD/DWS the
    fine measurement. Config: FOV ratio and noise ratio >= 10; a beam 0.3 mrad off axis is
    seen by the CCD only; a centred beam by both, and their measured scatter keeps the
    configured ratio (each std from 2000 samples x 4 channels: ~0.8 % spread; 10 %)."""
    ccd, qpd = aoa_params['ccd'], aoa_params['qpd']
    assert ccd.fov_half_rad >= 10 * qpd.fov_half_rad
    assert ccd.noise_rad >= 10 * qpd.noise_rad
    # the QPD resolves far below the 2 µrad beam divergence; the CCD below its own FOV
    assert qpd.noise_rad < 0.1 * 2e-6 and ccd.noise_rad < 0.01 * ccd.fov_half_rad
    rng = np.random.default_rng(34)
    q = random_quaternion(rng)
    sensors = {w: AoaSensor(aoa_params[w], w) for w in ('ccd', 'qpd')}
    for w, s in sensors.items():
        s.reset(SEED, 0)
    inten = max(strong_intensity(ccd), strong_intensity(qpd))
    off = [(True, beam_from(3e-4, 0.0, q, i + 1, 0.0), inten) for i in range(2)]
    assert sensors['ccd'].measure(q, 0.0, off)[0] == [True, True]
    assert sensors['qpd'].measure(q, 0.0, off)[0] == [False, False]
    centred = [(True, beam_from(0.0, 0.0, q, i + 1, 0.0), inten) for i in range(2)]
    stds = {}
    for w, s in sensors.items():
        vals = []
        for _ in range(2000):
            det, lam, eta, _ = s.measure(q, 0.0, centred)
            assert det == [True, True]
            vals.append(np.concatenate([lam, eta]))
        stds[w] = np.std(vals)
    assert stds['ccd'] / stds['qpd'] == near(ccd.noise_rad / qpd.noise_rad, 0.1)


# ================================================================== determinism
def test_sensor_streams_repeat_and_are_distinct(aoa_params, st_params):
    """Same (seed, sc) -> identical streams; another sc or seed -> different; and the five
    sensors of one spacecraft draw from five different streams (their standardised first
    draws differ: equal stream ids would make them identical)."""
    def first_draws(seed, sc):
        st = StarTracker(st_params)
        g = GrsReadout(GrsParams(np.ones(3), np.ones(3)), 2.0)    # sigma 1 per channel
        m = MosaAngleSensor(1.0, 2.0)                              # sigma 1
        c = AoaSensor(dataclasses.replace(aoa_params['ccd'], noise_rad=1e-6), 'ccd')
        p = AoaSensor(dataclasses.replace(aoa_params['qpd'], noise_rad=1e-6), 'qpd')
        for s in (st, g, m, c, p):
            s.reset(seed, sc)
        q = np.array([1.0, 0.0, 0.0, 0.0])
        out = {'st': small_rotvec(q, st.measure(q, None)[0])[0] / st_params.sigma_rad,
               'grs': g.measure(np.zeros((2, 6)))[0, 0],
               'mosa': m.measure(0.0)}
        for name, s in (('ccd', c), ('qpd', p)):
            beams = [(True, beam_from(0.0, 0.0, q, i + 1, 0.0), 1.0) for i in range(2)]
            out[name] = s.measure(q, 0.0, beams)[1][0] / 1e-6
        return np.array(list(out.values()))

    a = first_draws(SEED, 0)
    np.testing.assert_array_equal(a, first_draws(SEED, 0))
    assert np.all(np.abs(a - first_draws(SEED, 1)) > 1e-9)
    assert np.all(np.abs(a - first_draws(SEED + 1, 0)) > 1e-9)
    # pairwise different across sensors (1e-6: the standardisations are exact to ~1e-9)
    assert np.all(np.abs(a[:, None] - a[None, :])[np.triu_indices(5, 1)] > 1e-6)


# ================================================================== SensorsModule
def make_module(sc=0, seed=SEED, duration_s=20.0):
    p = params({'sim.duration_s': duration_s, 'sim.seed': seed})
    return SensorsModule(p, sc, RunInfo(p))


def truth_record(k, q_bi, r_i, alpha, tm_pose, paam_rad=(2.0e-6, 1.7e-6, 2.0e-6, -1.7e-6)):
    arr = codec_for('gw_msgs/SpacecraftTruth').template('')
    m = arr[0]
    m['step'] = k
    m['r_i_m'] = r_i
    m['q_bi']['w'], m['q_bi']['x'], m['q_bi']['y'], m['q_bi']['z'] = q_bi
    m['alpha_mosa2_rad'] = alpha
    for i in range(2):
        m['tm'][i]['r_h_m'] = tm_pose[i, :3]
        m['tm'][i]['phi_h_rad'] = tm_pose[i, 3:]
    m['paam_rad'] = paam_rad
    return m


def beams_record(k, benches):
    """benches: per bench (present, k_from_i, intensity)."""
    arr = codec_for('gw_msgs/ArrivingBeams').template('')
    m = arr[0]
    m['step'] = k
    for i, (present, kf, inten) in enumerate(benches):
        m['bench'][i]['present'] = present
        m['bench'][i]['k_from_i'] = kf
        m['bench'][i]['intensity_w_m2'] = inten
    return m


@pytest.fixture(scope='module')
def scene():
    """A fixed step input: SC 1 au from the Sun, boresight 150 deg from the Sun (the config's
    anti-Sun face), a beam at bench 1 inside the QPD field, none at bench 2."""
    rng = np.random.default_rng(41)
    r_i = AU * np.array([0.6, -0.7, 0.3]) / np.linalg.norm([0.6, -0.7, 0.3])
    sun = -r_i / np.linalg.norm(r_i)
    p = P0
    bore_b = np.array(p['sensors']['star_tracker']['boresight_b'])
    a = math.radians(150.0)
    bore_i = math.cos(a) * sun + math.sin(a) * unit_perp(sun, rng)
    q = attitude_with_boresight(bore_b, bore_i, 0.7)
    alpha = 2.0e-3
    pose = np.array([[1e-8, -5e-9, 2e-9, 1e-7, -1e-7, 5e-8],
                     [-3e-9, 4e-9, 1e-9, 0.0, 5e-8, -1e-7]])
    lam_eta = (1.5e-5, -2.0e-5)
    kf = beam_from(*lam_eta, q, 1, alpha)
    # the link's nominal intensity: 2 P / (pi (theta L)^2), P = 2 W, theta 2 µrad, L 3e9 m
    inten = 2 * 2.0 / (math.pi * (2e-6 * 3e9) ** 2)
    return dict(q=q, r_i=r_i, alpha=alpha, pose=pose, lam_eta=lam_eta,
                beams=[(True, kf, inten), (False, np.zeros(3), 0.0)],
                paam=np.array([2.0e-6, 1.7e-6, 2.0e-6, -1.7e-6]))


def run_module(mod, scene, n, r_i=None):
    frames = []
    for k in range(n):
        t = truth_record(k, scene['q'], scene['r_i'] if r_i is None else r_i, scene['alpha'],
                         scene['pose'])
        out = mod.step(k, {'truth': t, 'beams': beams_record(k, scene['beams'])})
        assert set(out) == {'frame'} and out['frame'].shape == (1,)
        frames.append(out['frame'])
    return frames


def test_sensors_module_frame_per_step(scene):
    """One SensorFrame per step with step and stamps of that step, and values consistent with
    the truth within their noise (5 sigma per value; 30 steps x ~20 values: a false alarm
    chance ~1e-4)."""
    mod = make_module()
    p = P0['sensors']
    frames = run_module(mod, scene, 30)
    sig_grs = np.concatenate([p['grs']['position_asd_m'], p['grs']['angle_asd_rad']]) * math.sqrt(FS / 2)
    sig_mosa = p['mosa_angle']['asd_rad'] * math.sqrt(FS / 2)
    for k, arr in enumerate(frames):
        m = arr[0]
        assert m['step'] == k
        t_ns = k * 100_000_000
        for part in ('star_tracker', 'grs', 'mosa_angle', 'ccd', 'qpd', 'paam'):
            assert m[part]['step'] == k
            assert (int(m[part]['header']['stamp']['sec']), int(m[part]['header']['stamp']['nanosec'])) \
                == divmod(t_ns, 1_000_000_000)
        st = m['star_tracker']
        q_m = np.array([st['q_bi_meas']['w'], st['q_bi_meas']['x'], st['q_bi_meas']['y'],
                        st['q_bi_meas']['z']])
        assert st['valid'] and st['status'] == 0
        assert st['sigma_rad'] == near(5.0e-6 * math.sqrt(math.pi / 2), 1e-12)
        assert abs(np.linalg.norm(q_m) - 1) < 1e-12
        assert np.all(np.abs(small_rotvec(scene['q'], q_m)) < 5 * st['sigma_rad'])
        g = m['grs']
        assert g['valid']
        meas = np.array([np.concatenate([g['tm'][i]['r_h_m'], g['tm'][i]['phi_h_rad']]) for i in range(2)])
        assert np.all(np.abs(meas - scene['pose']) < 5 * sig_grs)
        assert m['mosa_angle']['valid']
        assert abs(m['mosa_angle']['alpha_mosa2_rad'] - scene['alpha']) < 5 * sig_mosa
        # the PAAM readback: the angles the truth's mechanisms sit at, within its noise
        sig_paam = p['paam']['asd_rad'] * math.sqrt(FS / 2)
        assert m['paam']['valid']
        assert np.all(np.abs(np.asarray(m['paam']['paam_meas_rad']) - scene['paam']) < 5 * sig_paam)
        for part, code in (('ccd', 0), ('qpd', 1)):
            a = m[part]
            noise = p[part]['noise_rad']
            assert a['sensor'] == code
            assert list(a['detected']) == [True, False]
            assert abs(a['lambda_rad'][0] - scene['lam_eta'][0]) < 5 * noise
            assert abs(a['eta_rad'][0] - scene['lam_eta'][1]) < 5 * noise
            assert a['lambda_rad'][1] == 0.0 and a['eta_rad'][1] == 0.0 and a['power_w'][1] == 0.0
            d = P0['payload']['telescope_diameter_m']
            assert a['power_w'][0] == near(scene['beams'][0][2] * math.pi * d * d / 4, 1e-12)
        # publishable as the node does (frame_id of the module's output port), lossless
        stamp, frame_id, back = codec_for('gw_msgs/SensorFrame').decode(
            codec_for('gw_msgs/SensorFrame').encode(t_ns, arr, SensorsModule.OUTPUTS[0].frame_id))
        assert stamp == t_ns and frame_id == 'J2000'
        assert back['step'] == k and bool(back['ccd']['detected'][0])
        assert back['qpd']['lambda_rad'][0] == m['qpd']['lambda_rad'][0]


def test_sensors_module_star_tracker_blinded_by_the_sun(scene):
    """The module gives the tracker the Sun direction -r_i/|r_i|: put the Sun 10 deg from the
    boresight by moving the spacecraft to the other side of the Sun along the boresight."""
    mod = make_module()
    p = P0['sensors']['star_tracker']
    bore_i = rot(scene['q'], np.array(p['boresight_b']) / np.linalg.norm(p['boresight_b']))
    rng = np.random.default_rng(42)
    a = math.radians(10.0)
    sun_dir = math.cos(a) * bore_i + math.sin(a) * unit_perp(bore_i, rng)
    m = run_module(mod, scene, 2, r_i=-AU * sun_dir)[1][0]
    st = m['star_tracker']
    assert not st['valid'] and st['status'] == 1
    assert (st['q_bi_meas']['w'], st['q_bi_meas']['x'], st['q_bi_meas']['y'], st['q_bi_meas']['z']) \
        == (1.0, 0.0, 0.0, 0.0)
    assert m['grs']['valid'] and list(m['qpd']['detected']) == [True, False]


def test_sensors_module_is_deterministic_per_seed_and_spacecraft(scene):
    """Same seed and sc: bit-identical frames; another sc or seed: different noise in every
    part (star tracker, GRS, MOSA angle, CCD, QPD)."""
    ref = [f.tobytes() for f in run_module(make_module(0), scene, 10)]
    assert ref == [f.tobytes() for f in run_module(make_module(0), scene, 10)]

    def parts(frames):
        m = frames[3][0]
        return {'st': m['star_tracker']['q_bi_meas']['x'], 'grs': m['grs']['tm'][0]['r_h_m'][0],
                'mosa': m['mosa_angle']['alpha_mosa2_rad'], 'ccd': m['ccd']['lambda_rad'][0],
                'qpd': m['qpd']['lambda_rad'][0]}

    base = parts(run_module(make_module(0), scene, 10))
    for other in (make_module(1), make_module(0, seed=SEED + 1)):
        o = parts(run_module(other, scene, 10))
        for key in base:
            assert o[key] != base[key], key


def test_a_misaligned_star_tracker_reports_its_own_frame():
    """Mounting error m: q_meas = q_bi (x) exp(m) (x) noise, i.e. a constant error the
    flight software does not know; zero misalignment is the aligned tracker, bit for bit."""
    from gw_dynamics.models.sensors.core import StarTracker, StarTrackerParams
    q = Q.normalize(np.array([0.3, -0.2, 0.9, 0.1]))
    m = np.array([2e-5, -1e-5, 3e-5])
    aligned = StarTracker(StarTrackerParams.from_params(params()))
    tilted = StarTracker(StarTrackerParams.from_params(
        params({'sensors.star_tracker.misalignment_rad': m.tolist()})))
    quiet = StarTracker(StarTrackerParams.from_params(
        params({'sensors.star_tracker.misalignment_rad': m.tolist(),
                'sensors.star_tracker.mean_abs_error_rad': 0.0})))
    for s in (aligned, tilted, quiet):
        s.reset(3, 0)
    errs = []
    for _ in range(2000):
        a, b, c = aligned.measure(q)[0], tilted.measure(q)[0], quiet.measure(q)[0]
        errs.append(Q.to_rotvec(Q.mul(Q.conj(q), b)))
        # the same noise draw: the tilted sample is the aligned one turned by the mounting
        np.testing.assert_allclose(Q.mul(Q.mul(q, Q.from_rotvec(m)), Q.mul(Q.conj(q), a)), b,
                                   rtol=0, atol=1e-15)
    np.testing.assert_allclose(Q.to_rotvec(Q.mul(Q.conj(q), c)), m, rtol=1e-9)
    np.testing.assert_allclose(np.mean(errs, axis=0), m, atol=4 * 6.27e-6 / math.sqrt(2000))


def test_the_fault_schedule_strikes_its_sensor_in_its_window_only(scene):
    """The sensors module under a schedule (gw_dynamics.framework.faults), against the same
    seed without one: outside the windows every value is bit-identical (the noise streams
    draw every step either way); an outage reports invalid (STATUS_FAULT); a frozen tracker
    repeats the output before the fault as valid; a bias rotates the output in the tracker's
    frame; noise x10 scales the same draws; a MOSA angle dropout flags the value invalid."""
    def fault(kind, t0, value=None, unit='star_tracker'):
        d = {f'faults.{kind}.spacecraft': 'a', f'faults.{kind}.unit': unit,
             f'faults.{kind}.kind': kind, f'faults.{kind}.start_s': t0,
             f'faults.{kind}.duration_s': 0.5}
        if value is not None:
            d[f'faults.{kind}.value'] = value
        return d
    ov = {'sim.duration_s': 20.0, 'sim.seed': SEED, 'faults.enabled': True}
    for d in (fault('outage', 1.0), fault('frozen', 2.0), fault('bias', 3.0, [1e-4, 0.0, 0.0]),
              fault('noise', 4.0, 10.0), fault('dropout', 5.0, unit='mosa_angle')):
        ov.update(d)
    p = params(ov)
    faulty = run_module(SensorsModule(p, 0, RunInfo(p)), scene, 60)
    nominal = run_module(make_module(), scene, 60)

    def st(fr, k):
        s = fr[k][0]['star_tracker']
        q = s['q_bi_meas']
        return np.array([q['w'], q['x'], q['y'], q['z']]), bool(s['valid']), int(s['status'])
    windows = {range(10, 15), range(20, 25), range(30, 35), range(40, 45)}
    struck = set().union(*windows)
    for k in range(60):
        if k not in struck:
            assert faulty[k][0]['star_tracker'].tobytes() == nominal[k][0]['star_tracker'].tobytes(), k
        mo_f, mo_n = faulty[k][0]['mosa_angle'], nominal[k][0]['mosa_angle']
        assert float(mo_f['alpha_mosa2_rad']) == float(mo_n['alpha_mosa2_rad'])
        assert bool(mo_f['valid']) == (k not in range(50, 55)), k
    for k in range(10, 15):
        q, valid, status = st(faulty, k)
        assert not valid and status == 3
    q19 = st(nominal, 19)[0]
    for k in range(20, 25):
        q, valid, status = st(faulty, k)
        np.testing.assert_array_equal(q, q19)
        assert valid and status == 0
    for k in range(30, 35):
        q_n, q_f = st(nominal, k)[0], st(faulty, k)[0]
        np.testing.assert_allclose(q_f, Q.mul(q_n, Q.from_rotvec(np.array([1e-4, 0.0, 0.0]))),
                                   rtol=0, atol=1e-15)
    q_true = scene['q']
    for k in range(40, 45):
        e_n = Q.to_rotvec(Q.mul(Q.conj(q_true), st(nominal, k)[0]))
        e_f = Q.to_rotvec(Q.mul(Q.conj(q_true), st(faulty, k)[0]))
        np.testing.assert_allclose(e_f, 10.0 * e_n, rtol=1e-6, atol=1e-13)
    # another spacecraft's sensors are not struck by A's schedule
    other = run_module(SensorsModule(p, 1, RunInfo(p)), scene, 60)
    other_nominal = run_module(make_module(sc=1), scene, 60)
    assert all(a[0].tobytes() == b[0].tobytes() for a, b in zip(other, other_nominal))


def test_grs_channel_faults_strike_their_test_mass_only(scene):
    """A dropout of TM2's channel flags it out (zeros; the unit still valid, TM1 untouched);
    a saturation of TM1's puts its position channels at the full scale (nothing flags it),
    its angles and TM2 untouched; outside the windows every GRS byte is the nominal run's."""
    ov = {'sim.duration_s': 20.0, 'sim.seed': SEED, 'faults.enabled': True}
    for name, tm, kind, t0 in (('d2', 2, 'dropout', 1.0), ('s1', 1, 'saturation', 2.0)):
        ov.update({f'faults.{name}.spacecraft': 'a', f'faults.{name}.unit': 'grs',
                   f'faults.{name}.test_mass': tm, f'faults.{name}.kind': kind,
                   f'faults.{name}.start_s': t0, f'faults.{name}.duration_s': 0.5})
    p = params(ov)
    faulty = run_module(SensorsModule(p, 0, RunInfo(p)), scene, 40)
    nominal = run_module(make_module(), scene, 40)
    rng = p['sensors']['grs']['range_m']
    for k in range(40):
        g_f, g_n = faulty[k][0]['grs'], nominal[k][0]['grs']
        assert bool(g_f['valid'])
        if k in range(10, 15):
            assert list(g_f['tm_out']) == [False, True]
            assert g_f['tm'][0].tobytes() == g_n['tm'][0].tobytes()
            assert np.all(np.array(g_f['tm'][1]['r_h_m']) == 0.0)
        elif k in range(20, 25):
            assert list(g_f['tm_out']) == [False, False]
            assert np.all(np.array(g_f['tm'][0]['r_h_m']) == rng)
            assert g_f['tm'][0]['phi_h_rad'].tobytes() == g_n['tm'][0]['phi_h_rad'].tobytes()
            assert g_f['tm'][1].tobytes() == g_n['tm'][1].tobytes()
        else:
            assert g_f.tobytes() == g_n.tobytes(), k
