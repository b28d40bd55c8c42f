"""WGS-84 geodesy: geodetic <-> ECEF <-> the scenario's local NED frame (SPEC §2), float64.

**Conversion used for real scenery.** FlightGear's terrain tiles (SimGear BTG) store vertices as
float32 offsets from a float64 ECEF centre (WGS-84 Earth-centred, Earth-fixed: x through (0°N, 0°E),
z through the north pole, metres). The scenario's world frame is a *local tangent plane* at the
scenario origin ``(lat0, lon0, h0)`` (geodetic, WGS-84 ellipsoid height): x north, y east, z down
(NED), metres, origin at the reference point. A point ``p`` (ECEF) maps to

    ned = R_ned_from_ecef @ (p - p0),    p0 = ecef_from_geodetic(lat0, lon0, h0)

    R_ned_from_ecef = [[-sin(lat0) cos(lon0), -sin(lat0) sin(lon0),  cos(lat0)],
                       [-sin(lon0),            cos(lon0),            0        ],
                       [-cos(lat0) cos(lon0), -cos(lat0) sin(lon0), -sin(lat0)]]

i.e. a rigid rotation plus translation: straight lines stay straight and distances are exact; "down"
is the ellipsoid normal at the origin only, so the ground's *z* grows with distance d as the Earth curves
away (about d² / (2 R) ≈ 7.8 m at 10 km) - terrain heights in NED are true positions, not heights above
the ellipsoid at each point. All arithmetic is float64 (a float32 ECEF coordinate alone has ~0.5 m
steps at the Earth's radius); tile vertices are added to their centre in float64 before converting.

Geodetic -> ECEF is the closed form ``x = (N + h) cos(lat) cos(lon)``, ``y = (N + h) cos(lat) sin(lon)``,
``z = (N (1 - e²) + h) sin(lat)``, ``N = a / sqrt(1 - e² sin²(lat))``; ECEF -> geodetic uses Bowring's
initial value and two refinements (round trip < 1e-8 m in height, < 1e-13 deg, from -500 m to 30 km).
"""

from __future__ import annotations

import numpy as np

__all__ = ["WGS84_A_M", "WGS84_E2", "WGS84_F", "LocalTangentPlane", "ecef_from_geodetic", "geodetic_from_ecef"]

WGS84_A_M = 6378137.0
WGS84_F = 1.0 / 298.257223563
WGS84_B_M = WGS84_A_M * (1.0 - WGS84_F)
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)
_EP2 = WGS84_E2 / (1.0 - WGS84_E2)


def _check_lat_lon(lat, lon, name="lat_deg"):
    lat = np.asarray(lat, dtype=np.float64)
    lon = np.asarray(lon, dtype=np.float64)
    if not np.all(np.isfinite(lat)) or np.any(np.abs(lat) > 90.0):
        raise ValueError(f"{name}: {lat!r} is not allowed; expected finite values in [-90, 90]")
    if not np.all(np.isfinite(lon)):
        raise ValueError(f"lon_deg: {lon!r} is not allowed; expected finite values")
    return lat, lon


def ecef_from_geodetic(lat_deg, lon_deg, h_m) -> np.ndarray:
    """WGS-84 geodetic coordinates to ECEF.

    Parameters
    ----------
    lat_deg, lon_deg : float or (N,) array_like
        Geodetic latitude and longitude, degrees.
    h_m : float or (N,) array_like
        Height above the ellipsoid, metres.

    Returns
    -------
    (3,) or (N, 3) ndarray of float64
        ECEF metres (a single point gives shape (3,)).
    """
    lat, lon = _check_lat_lon(lat_deg, lon_deg)
    h = np.asarray(h_m, dtype=np.float64)
    if not np.all(np.isfinite(h)):
        raise ValueError(f"h_m: {h_m!r} is not allowed; expected finite metres")
    la, lo = np.radians(lat), np.radians(lon)
    sl = np.sin(la)
    n = WGS84_A_M / np.sqrt(1.0 - WGS84_E2 * sl * sl)
    x = (n + h) * np.cos(la) * np.cos(lo)
    y = (n + h) * np.cos(la) * np.sin(lo)
    z = (n * (1.0 - WGS84_E2) + h) * sl
    return np.stack(np.broadcast_arrays(x, y, z), axis=-1)


def geodetic_from_ecef(xyz):
    """ECEF to WGS-84 geodetic coordinates.

    Parameters
    ----------
    xyz : (3,) or (N, 3) array_like
        ECEF metres.

    Returns
    -------
    lat_deg, lon_deg, h_m : float or (N,) ndarray of float64
    """
    p3 = np.asarray(xyz, dtype=np.float64)
    if p3.shape[-1:] != (3,) or not np.all(np.isfinite(p3)):
        raise ValueError(f"xyz: shape {p3.shape} is not allowed; expected finite (3,) or (N, 3) metres")
    x, y, z = p3[..., 0], p3[..., 1], p3[..., 2]
    lon = np.arctan2(y, x)
    p = np.hypot(x, y)
    # Bowring's parametric-latitude start, then refine
    beta = np.arctan2(z * WGS84_A_M, p * WGS84_B_M)
    lat = np.arctan2(z + _EP2 * WGS84_B_M * np.sin(beta) ** 3, p - WGS84_E2 * WGS84_A_M * np.cos(beta) ** 3)
    for _ in range(2):
        beta = np.arctan2((1.0 - WGS84_F) * np.sin(lat), np.cos(lat))
        lat = np.arctan2(z + _EP2 * WGS84_B_M * np.sin(beta) ** 3, p - WGS84_E2 * WGS84_A_M * np.cos(beta) ** 3)
    sl = np.sin(lat)
    # height: a form that is stable at all latitudes (no division by cos(lat))
    h = p * np.cos(lat) + z * sl - WGS84_A_M * np.sqrt(1.0 - WGS84_E2 * sl * sl)
    out = np.degrees(lat), np.degrees(lon), h
    if p3.ndim == 1:
        return tuple(float(v) for v in out)
    return out


class LocalTangentPlane:
    """The scenario's world frame: local NED at a geodetic origin (see the module docstring).

    Parameters
    ----------
    lat0_deg, lon0_deg : float
        Origin latitude and longitude, degrees (WGS-84).
    h0_m : float
        Origin height above the ellipsoid, metres (the ground at the reference point).

    Attributes
    ----------
    origin_ecef_m : (3,) ndarray
    R_ned_from_ecef : (3, 3) ndarray
    R_ecef_from_ned : (3, 3) ndarray
    """

    def __init__(self, lat0_deg: float, lon0_deg: float, h0_m: float = 0.0):
        for name, v in (("lat0_deg", lat0_deg), ("lon0_deg", lon0_deg), ("h0_m", h0_m)):
            if not isinstance(v, (int, float, np.floating, np.integer)) or not np.isfinite(v):
                raise ValueError(f"{name}: {v!r} is not allowed; expected a finite number")
        if abs(lat0_deg) > 90:
            raise ValueError(f"lat0_deg: {lat0_deg!r} is not allowed; expected [-90, 90]")
        self.lat0_deg, self.lon0_deg, self.h0_m = float(lat0_deg), float(lon0_deg), float(h0_m)
        la, lo = np.radians(self.lat0_deg), np.radians(self.lon0_deg)
        sla, cla, slo, clo = np.sin(la), np.cos(la), np.sin(lo), np.cos(lo)
        self.R_ned_from_ecef = np.array([[-sla * clo, -sla * slo, cla],
                                         [-slo, clo, 0.0],
                                         [-cla * clo, -cla * slo, -sla]])
        self.R_ecef_from_ned = self.R_ned_from_ecef.T
        self.origin_ecef_m = ecef_from_geodetic(self.lat0_deg, self.lon0_deg, self.h0_m)

    def __repr__(self) -> str:
        return f"LocalTangentPlane({self.lat0_deg!r}, {self.lon0_deg!r}, {self.h0_m!r})"

    @staticmethod
    def _pts(a, name):
        a = np.asarray(a, dtype=np.float64)
        if a.shape[-1:] != (3,):
            raise ValueError(f"{name}: shape {a.shape} is not allowed; expected (3,) or (N, 3)")
        return a

    def ned_from_ecef(self, xyz) -> np.ndarray:
        """(N, 3) ECEF metres -> (N, 3) NED metres (x north, y east, z down)."""
        p = self._pts(xyz, "xyz")
        return (p - self.origin_ecef_m) @ self.R_ned_from_ecef.T

    def ecef_from_ned(self, ned) -> np.ndarray:
        """(N, 3) NED metres -> (N, 3) ECEF metres."""
        p = self._pts(ned, "ned")
        return p @ self.R_ned_from_ecef + self.origin_ecef_m

    def ned_from_geodetic(self, lat_deg, lon_deg, h_m) -> np.ndarray:
        """Geodetic (degrees, ellipsoid metres) -> NED metres, (3,) or (N, 3)."""
        return self.ned_from_ecef(ecef_from_geodetic(lat_deg, lon_deg, h_m))

    def geodetic_from_ned(self, ned):
        """NED metres -> (lat_deg, lon_deg, h_m)."""
        return geodetic_from_ecef(self.ecef_from_ned(ned))

    def down_axis_ecef(self) -> np.ndarray:
        """(3,) unit vector of the local 'down' (ellipsoid normal, inward) in ECEF."""
        return self.R_ecef_from_ned[:, 2].copy()
