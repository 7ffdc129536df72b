"""Frames and units: the world's NED metres ⇄ WGS-84 lat/lon/AMSL, Euler angles ⇄ quaternion.

A flat-earth (equirectangular) projection around the world's geodetic origin: at a few hundred
metres from it the error is millimetres, far below anything the app could notice.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sitl_stub.world import World

EARTH_RADIUS_M = 6378137.0
"""WGS-84 equatorial radius."""


@dataclass(frozen=True)
class GeoPoint:
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float


def ned_to_geo(world: World, n_m: float, e_m: float, d_m: float) -> GeoPoint:
    p = world.params
    lat = p.origin_lat_deg + math.degrees(n_m / EARTH_RADIUS_M)
    lon = p.origin_lon_deg + math.degrees(
        e_m / (EARTH_RADIUS_M * math.cos(math.radians(p.origin_lat_deg)))
    )
    return GeoPoint(lat, lon, p.origin_alt_m - d_m)


def geo_to_ned(
    world: World, lat_deg: float, lon_deg: float, alt_amsl_m: float
) -> tuple[float, float, float]:
    p = world.params
    n = math.radians(lat_deg - p.origin_lat_deg) * EARTH_RADIUS_M
    e = (
        math.radians(lon_deg - p.origin_lon_deg)
        * EARTH_RADIUS_M
        * math.cos(math.radians(p.origin_lat_deg))
    )
    return n, e, p.origin_alt_m - alt_amsl_m


def euler_to_quaternion(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )
