"""The Earth at a place: normal gravity and the Earth rate against pyins' own Earth model, and a
Place computing them once."""

import numpy as np
import pyins.earth
import pytest

from odfdist.errors import InputError
from odfdist.model.earth import EARTH_RATE_RAD_S, Place, earth_rate_ned_vector, normal_gravity


@pytest.mark.parametrize("lat_deg", [-80.0, -45.0, -3.0, 0.0, 12.5, 45.0, 89.0])
def test_normal_gravity_on_the_ellipsoid_is_somiglianas_as_pyins_writes_it(lat_deg):
    # pyins.earth.gravity is Somigliana's formula too, with its own height correction: equal on the ellipsoid
    assert normal_gravity(lat_deg, 0.0) == pytest.approx(pyins.earth.gravity(lat_deg, 0.0), abs=1e-9)


def test_the_earth_rate_in_ned_is_pyins_one():
    for lat_deg in (-60.0, 0.0, 30.0, 75.0):
        # pyins' rate is 7.292115e-5 rad/s, WGS-84's 7.2921151467e-5: the same to 2.0e-8 relative
        np.testing.assert_allclose(earth_rate_ned_vector(lat_deg), pyins.earth.rate_n(lat_deg), rtol=2.5e-8, atol=1e-16)


def test_a_place_holds_its_gravity_and_earth_rate():
    place = Place(45.0, 10.0, 100.0)
    assert place.gravity_m_s2 == normal_gravity(45.0, 100.0)
    np.testing.assert_array_equal(place.gravity_ned_m_s2, [0.0, 0.0, normal_gravity(45.0, 100.0)])
    np.testing.assert_array_equal(place.earth_rate_ned_rad_s, earth_rate_ned_vector(45.0))
    assert np.linalg.norm(place.earth_rate_ned_rad_s) == pytest.approx(EARTH_RATE_RAD_S, rel=1e-15)
    place.earth_rate_ned_rad_s[0] = 0.0   # a fresh array each time: a caller's change stays the caller's
    np.testing.assert_array_equal(place.earth_rate_ned_rad_s, earth_rate_ned_vector(45.0))
    assert Place(45.0, 10.0, 100.0) == place and Place(45.0, 10.0, 200.0) != place


def test_a_place_at_a_pole_is_refused_naming_the_latitude():
    with pytest.raises(InputError, match=r"^`lat_deg`: 90.0 must lie strictly between -90 and 90 degrees$"):
        Place(90.0)
