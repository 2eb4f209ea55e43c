"""odfdist's overlapping Allan deviation (imu.allan.overlapping_adev) against allantools' ``oadev``,
the field's reference implementation (NIST SP 1065 eq. 11), which the runtime no longer installs."""

import allantools
import numpy as np
import pytest

from odfdist.imu.allan import octave_taus, overlapping_adev


@pytest.mark.parametrize("n, dt_s", [(60001, 0.01), (1000, 0.005), (57, 0.1), (4001, 1 / 400)])
def test_overlapping_adev_is_allantools_oadev(n, dt_s):
    """White noise, a random walk, a quantized step and an offset (which the phase removes): the
    same taus and deviations to rounding, up to averaging times a third of the log."""
    rng = np.random.default_rng(n)
    rate = (rng.standard_normal(n) * 0.01 + np.cumsum(rng.standard_normal(n)) * 1e-4
            + np.round(rng.standard_normal(n) * 3) * 1e-3 + 3.0)
    taus = np.concatenate([octave_taus(dt_s, n * dt_s), [n * dt_s / 3]]) if n * dt_s / 5 >= 4 * dt_s \
        else dt_s * np.array([1.0, 2.0, 3.0, 20.0])
    ours = overlapping_adev(rate, dt_s, taus)
    theirs = allantools.oadev(rate, rate=1.0 / dt_s, data_type="freq", taus=taus)
    assert np.allclose(ours[0], theirs[0], rtol=1e-12, atol=0)
    assert np.allclose(ours[1], theirs[1], rtol=1e-12, atol=0)
