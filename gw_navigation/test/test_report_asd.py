"""The estimator figure's spectrum (report.log_binned_asd): Welch's ASD averaged in log-spaced
bins, checked on white noise (flat at sqrt(2 sigma^2 / fs)) and against the raw Welch ASD."""
import numpy as np

from gw_navigation.evaluation import analysis as A
from gw_navigation.evaluation.report import log_binned_asd


def test_white_noise_is_flat_at_its_level_in_log_bins():
    fs, sigma = 10.0, 3.0e-7
    e = np.random.default_rng(7).normal(0.0, sigma, (40000, 3))
    f, asd = log_binned_asd(e, fs, per_decade=10)
    assert np.all(np.diff(f) > 0) and f[0] > 0 and f[-1] <= fs / 2
    assert len(f) < 60                                   # binned: not thousands of points
    level = np.sqrt(2 * sigma ** 2 / fs)
    # the top decade's bins average hundreds of Welch bins: each at the white level
    np.testing.assert_allclose(asd[f > fs / 20], level, rtol=0.1)
    # each bin is the mean PSD of the Welch bins it holds
    fw, aw = A.psd(e, fs, nperseg=2 ** 15)
    top = fw[1:] >= f[-1] / 1.2
    assert abs(asd[-1, 0] ** 2 / np.mean(aw[1:][top, 0] ** 2) - 1) < 0.3
