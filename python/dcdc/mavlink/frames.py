"""Frames: the plan's shared ENU frame, each vehicle's LOCAL_NED, and the
geodetic reference that ties them together.

ENU: x east, y north, z up (the project's internal frame). LOCAL_NED (MAVLink
frame 1): x north, y east, z down, origin where the vehicle's estimator
started (its home, unless the vehicles share one origin). The conversion of
positions, velocities and accelerations is the same axis swap; yaw is
measured from east counter-clockwise in ENU and from north clockwise in NED.

Geodetic coordinates use PX4's local projection (azimuthal equidistant on a
sphere of radius 6371 km about a reference point, ``map_projection`` in
PX4's ``geo.cpp``), so a harness and a bridge that share a reference agree to
well under a millimetre over a few kilometres.
"""

from __future__ import annotations

import math

import numpy as np

EARTH_RADIUS_M = 6371000.0

#: PX4 SITL's default home (Zurich), used when nothing else is given.
DEFAULT_REFERENCE = (47.397742, 8.545594, 488.0)


def enu_to_ned(v_enu) -> np.ndarray:
    """(..., 3) ENU vectors (positions, velocities or accelerations) to NED."""
    v = np.asarray(v_enu, dtype=float)
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


def ned_to_enu(v_ned) -> np.ndarray:
    """(..., 3) NED vectors to ENU (the inverse of :func:`enu_to_ned`)."""
    v = np.asarray(v_ned, dtype=float)
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


def yaw_enu_to_ned(yaw_enu):
    """Heading from east counter-clockwise (rad) to heading from north clockwise, in (-pi, pi]."""
    return _wrap(math.pi / 2 - np.asarray(yaw_enu, dtype=float))


def yaw_ned_to_enu(yaw_ned):
    return _wrap(math.pi / 2 - np.asarray(yaw_ned, dtype=float))


def _wrap(a):
    out = np.mod(np.asarray(a) + math.pi, 2 * math.pi) - math.pi
    out = np.where(out == -math.pi, math.pi, out)
    return float(out) if np.ndim(out) == 0 else out


class LocalFrame:
    """A vehicle's LOCAL_NED frame inside the shared ENU frame: its origin
    ``origin_enu`` (3,) m. ``to_local(p_enu)`` gives NED coordinates."""

    def __init__(self, origin_enu):
        self.origin_enu = np.asarray(origin_enu, dtype=float).reshape(3)

    def position_to_local(self, p_enu) -> np.ndarray:
        return enu_to_ned(np.asarray(p_enu, dtype=float) - self.origin_enu)

    def position_to_shared(self, p_ned) -> np.ndarray:
        return ned_to_enu(p_ned) + self.origin_enu

    def __repr__(self) -> str:
        return f"LocalFrame(origin_enu={self.origin_enu.tolist()})"


class GeoReference:
    """A geodetic point (lat, lon in degrees, alt in metres AMSL) that is the
    origin of a local tangent frame (PX4's azimuthal equidistant projection)."""

    def __init__(self, lat_deg: float, lon_deg: float, alt_m: float = 0.0):
        if not (-90 < lat_deg < 90 and -180 <= lon_deg <= 180 and math.isfinite(alt_m)):
            raise ValueError(f"geodetic reference ({lat_deg}, {lon_deg}, {alt_m}) is out of range")
        self.lat_deg, self.lon_deg, self.alt_m = float(lat_deg), float(lon_deg), float(alt_m)
        self._lat = math.radians(lat_deg)
        self._lon = math.radians(lon_deg)
        self._sin_lat = math.sin(self._lat)
        self._cos_lat = math.cos(self._lat)

    def enu_to_geodetic(self, p_enu) -> np.ndarray:
        """(..., 3) ENU metres to (..., 3) (lat deg, lon deg, alt m AMSL)."""
        p = np.asarray(p_enu, dtype=float)
        x = p[..., 1] / EARTH_RADIUS_M  # north
        y = p[..., 0] / EARTH_RADIUS_M  # east
        c = np.hypot(x, y)
        safe = np.where(c > 0, c, 1.0)
        sin_c, cos_c = np.sin(c), np.cos(c)
        lat = np.where(c > 0, np.arcsin(cos_c * self._sin_lat + (x * sin_c * self._cos_lat) / safe),
                       self._lat)
        lon = np.where(c > 0, self._lon + np.arctan2(y * sin_c, c * self._cos_lat * cos_c
                                                     - x * self._sin_lat * sin_c), self._lon)
        return np.stack([np.degrees(lat), np.degrees(lon), p[..., 2] + self.alt_m], axis=-1)

    def geodetic_to_enu(self, lla) -> np.ndarray:
        """(..., 3) (lat deg, lon deg, alt m AMSL) to ENU metres."""
        g = np.asarray(lla, dtype=float)
        lat, lon = np.radians(g[..., 0]), np.radians(g[..., 1])
        sin_lat, cos_lat = np.sin(lat), np.cos(lat)
        cos_d_lon = np.cos(lon - self._lon)
        arg = np.clip(self._sin_lat * sin_lat + self._cos_lat * cos_lat * cos_d_lon, -1.0, 1.0)
        c = np.arccos(arg)
        k = np.where(np.abs(c) > 0, c / np.where(np.sin(c) == 0, 1.0, np.sin(c)), 1.0)
        north = k * (self._cos_lat * sin_lat - self._sin_lat * cos_lat * cos_d_lon) * EARTH_RADIUS_M
        east = k * cos_lat * np.sin(lon - self._lon) * EARTH_RADIUS_M
        return np.stack([east, north, g[..., 2] - self.alt_m], axis=-1)

    def __repr__(self) -> str:
        return f"GeoReference({self.lat_deg!r}, {self.lon_deg!r}, {self.alt_m!r})"


def parse_reference(text: str) -> GeoReference:
    """'LAT,LON' or 'LAT,LON,ALT' (degrees, metres AMSL)."""
    try:
        parts = [float(x) for x in text.split(",")]
        if len(parts) not in (2, 3):
            raise ValueError
    except ValueError:
        raise ValueError(f"geodetic reference {text!r}: expected LAT,LON or LAT,LON,ALT") from None
    return GeoReference(*parts)
