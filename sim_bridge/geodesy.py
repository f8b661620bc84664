"""Local NED about a fixed home to WGS84 latitude, longitude and altitude, in plain floats. Pure.

pymap3d.ned2geodetic, step for step (geodetic2ecef of home, enu2uvw, ecef2geodetic by You
(2000), "Transformation of Cartesian to Geodetic Coordinates without Iterations", eqns. 4a-c,
7 and 13), with home's ECEF point and trigonometry worked out once: pymap3d goes through numpy
arrays and costs about 60 us a call, and the plant converts at GLOBAL_POSITION_INT's and
GPS_RAW_INT's rates and for every geo detection. tests/test_plant_geodesy.py holds it to
pymap3d within 1e-12 deg and 1e-6 m.
"""

from __future__ import annotations

import math

WGS84_A_M = 6378137.0  # semi-major axis
WGS84_B_M = 6356752.31424518  # semi-minor axis (pymap3d's Ellipsoid "wgs84")


class LocalFrame:
    """The NED frame about home (lat_deg, lon_deg, alt_m AMSL), to geodetic."""

    def __init__(self, lat_deg: float, lon_deg: float, alt_m: float) -> None:
        lat, lon = math.radians(lat_deg), math.radians(lon_deg)
        a, b = WGS84_A_M, WGS84_B_M
        n = a**2 / math.hypot(a * math.cos(lat), b * math.sin(lat))
        self._x0 = (n + alt_m) * math.cos(lat) * math.cos(lon)
        self._y0 = (n + alt_m) * math.cos(lat) * math.sin(lon)
        self._z0 = (n * (b / a) ** 2 + alt_m) * math.sin(lat)
        self._sin_lat, self._cos_lat = math.sin(lat), math.cos(lat)
        self._sin_lon, self._cos_lon = math.sin(lon), math.cos(lon)

    def geodetic(self, north: float, east: float, down: float) -> tuple[float, float, float]:
        """Latitude, longitude (deg) and altitude (m) of a NED point (m) about home."""
        up = -down
        t = self._cos_lat * up - self._sin_lat * north  # enu2uvw
        w = self._sin_lat * up + self._cos_lat * north
        u = self._cos_lon * t - self._sin_lon * east
        v = self._sin_lon * t + self._cos_lon * east
        return _ecef2geodetic(self._x0 + u, self._y0 + v, self._z0 + w)


def _ecef2geodetic(x: float, y: float, z: float) -> tuple[float, float, float]:
    """You (2000) as pymap3d.ecef2geodetic writes it, away from the poles and the centre."""
    a, b = WGS84_A_M, WGS84_B_M
    r = math.sqrt(x**2 + y**2 + z**2)
    e = math.sqrt(a**2 - b**2)
    u = math.sqrt(0.5 * (r**2 - e**2) + 0.5 * math.hypot(r**2 - e**2, 2 * e * z))  # eqn. 4a
    hxy = math.hypot(x, y)
    hue = math.hypot(u, e)
    beta = math.atan(hue / u * z / hxy)  # eqn. 4b
    beta += ((b * u - a * hue + e**2) * math.sin(beta)) / (
        a * hue * 1 / math.cos(beta) - e**2 * math.cos(beta)
    )
    lat = math.atan(a / b * math.tan(beta))  # eqn. 4c
    lon = math.atan2(y, x)
    alt = math.hypot(z - b * math.sin(beta), hxy - a * math.cos(beta))  # eqn. 7
    if x**2 / a**2 + y**2 / a**2 + z**2 / b**2 < 1:
        alt = -alt  # inside the ellipsoid
    return math.degrees(lat), math.degrees(lon), alt
