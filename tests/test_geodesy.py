"""WGS-84 geodesy and the local NED tangent plane (vsaa.geodesy)."""

import numpy as np
import pytest

from vsaa.geodesy import WGS84_A_M, LocalTangentPlane, ecef_from_geodetic, geodetic_from_ecef


def test_known_points():
    assert np.allclose(ecef_from_geodetic(0.0, 0.0, 0.0), [WGS84_A_M, 0, 0])
    assert np.allclose(ecef_from_geodetic(90.0, 0.0, 0.0), [0, 0, 6356752.314245], atol=1e-6)
    assert np.allclose(ecef_from_geodetic(0.0, 90.0, 100.0), [0, WGS84_A_M + 100, 0], atol=1e-6)


def test_geodetic_ecef_round_trip():
    rng = np.random.default_rng(1)
    lat = rng.uniform(-90, 90, 2000)
    lon = rng.uniform(-180, 180, 2000)
    h = rng.uniform(-500, 30000, 2000)
    la, lo, hh = geodetic_from_ecef(ecef_from_geodetic(lat, lon, h))
    assert np.abs(la - lat).max() < 1e-10
    assert np.abs((lo - lon + 180) % 360 - 180).max() < 1e-10
    assert np.abs(hh - h).max() < 1e-6
    # a single point gives floats
    assert isinstance(geodetic_from_ecef(ecef_from_geodetic(21.3, -157.9, 4.0))[0], float)


def test_ltp_axes_and_round_trips():
    ltp = LocalTangentPlane(21.3187, -157.9225, 4.0)
    assert np.allclose(ltp.ned_from_geodetic(21.3187, -157.9225, 4.0), 0, atol=1e-8)
    # 100 m up is -100 m down; a point slightly north has positive x; slightly east positive y
    assert np.allclose(ltp.ned_from_geodetic(21.3187, -157.9225, 104.0), [0, 0, -100], atol=1e-6)
    n = ltp.ned_from_geodetic(21.3287, -157.9225, 4.0)
    e = ltp.ned_from_geodetic(21.3187, -157.9125, 4.0)
    assert n[0] > 1100 and abs(n[1]) < 1e-6 and e[1] > 1000 and abs(e[0]) < 0.1
    assert np.allclose(ltp.R_ned_from_ecef @ ltp.R_ecef_from_ned, np.eye(3))
    rng = np.random.default_rng(2)
    ned = rng.uniform(-20000, 20000, (500, 3))
    assert np.abs(ltp.ned_from_ecef(ltp.ecef_from_ned(ned)) - ned).max() < 1e-8
    lat, lon, h = ltp.geodetic_from_ned(ned)
    assert np.abs(ltp.ned_from_geodetic(lat, lon, h) - ned).max() < 1e-6
    # the earth curves away: 10 km north on the ellipsoid is ~7.8 m below the tangent plane
    far = ltp.ned_from_geodetic(21.3187 + 10000 / 110700, -157.9225, 4.0)
    assert 7.0 < far[2] < 8.6


def test_validation():
    with pytest.raises(ValueError, match="lat0_deg"):
        LocalTangentPlane(95.0, 0.0)
    with pytest.raises(ValueError, match="h0_m"):
        LocalTangentPlane(0.0, 0.0, float("nan"))
    with pytest.raises(ValueError, match="lat_deg"):
        ecef_from_geodetic(91.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="xyz"):
        geodetic_from_ecef([1.0, 2.0])
    with pytest.raises(ValueError, match="ned"):
        LocalTangentPlane(0.0, 0.0).ecef_from_ned(np.zeros((3, 2)))
