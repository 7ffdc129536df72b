"""Pure guidance laws: each flight mode's velocity command (NED m/s) from the state and a target.

These are the outer loops PX4 runs above its velocity controller (which ``sitl_stub.vehicle``
models): a saturated P position controller for Hold, the takeoff climb, the landing descent profile
and the offboard setpoint interpretation. No state lives here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sitl_stub.params import ParamTable

FloatArray = NDArray[np.float64]

XY_P_PER_S = 0.95
"""PX4 MPC_XY_P: horizontal velocity per metre of position error. With the vehicle's 0.25 s velocity
lag this is just over-damped, so Hold settles without overshooting its point."""
Z_P_PER_S = 1.0
"""PX4 MPC_Z_P."""


@dataclass(frozen=True)
class Limits:
    """Speed limits of the position controller (PX4 MPC_XY_VEL_MAX, MPC_Z_VEL_MAX_UP/DN)."""

    xy_m_s: float
    up_m_s: float
    down_m_s: float


@dataclass(frozen=True)
class LandProfile:
    """PX4's landing descent speeds by height above the surface below.

    ``fast_m_s`` above ``alt1_m``, ``land_m_s`` below ``alt2_m``, linear in between.
    """

    fast_m_s: float
    land_m_s: float
    alt1_m: float
    alt2_m: float


@dataclass(frozen=True)
class OffboardTarget:
    """One SET_POSITION_TARGET_LOCAL_NED, already in world NED and with the frame resolved.

    ``None`` fields were masked out by ``type_mask``. ``body_frame`` means vx is forward, vy right
    (MAV_FRAME_BODY_NED: rotated by the current heading only).
    """

    pos_ned_m: tuple[float, float, float] | None
    vel_m_s: tuple[float, float, float] | None
    yaw_rad: float | None
    yaw_rate_rad_s: float | None
    body_frame: bool


def saturate(vel: FloatArray, lim: Limits) -> FloatArray:
    out = np.array(vel, dtype=np.float64)
    h = float(np.hypot(out[0], out[1]))
    if h > lim.xy_m_s > 0.0:
        out[:2] *= lim.xy_m_s / h
    out[2] = float(np.clip(out[2], -lim.up_m_s, lim.down_m_s))
    return out


def hold(pos: FloatArray, target: FloatArray, lim: Limits, *, blind: bool = False) -> FloatArray:
    """P position control toward ``target``; ``blind`` (no position estimate) holds only height."""
    err = np.asarray(target, dtype=np.float64) - pos
    vel = np.array([XY_P_PER_S * err[0], XY_P_PER_S * err[1], Z_P_PER_S * err[2]])
    if blind:
        vel[:2] = 0.0
    return saturate(vel, lim)


def climb_to(pos: FloatArray, target: FloatArray, climb_m_s: float, lim: Limits) -> FloatArray:
    """Hold the horizontal target and climb at ``climb_m_s``, slowing down near the height."""
    vel = hold(pos, target, lim)
    err_up = float(pos[2] - target[2])
    vel[2] = -float(np.clip(Z_P_PER_S * err_up, -lim.down_m_s, climb_m_s))
    return vel


def land_speed(profile: LandProfile, height_m: float) -> float:
    """Descent speed for the height above the surface below (a rangefinder's reading)."""
    if height_m >= profile.alt1_m:
        return profile.fast_m_s
    if height_m <= profile.alt2_m or profile.alt1_m <= profile.alt2_m:
        return profile.land_m_s
    f = (height_m - profile.alt2_m) / (profile.alt1_m - profile.alt2_m)
    return profile.land_m_s + f * (profile.fast_m_s - profile.land_m_s)


def land(
    pos: FloatArray,
    target_ne: FloatArray,
    height_m: float,
    profile: LandProfile,
    lim: Limits,
    *,
    blind: bool = False,
) -> FloatArray:
    """Descend holding the horizontal point (PX4 Land does not follow anything moving below)."""
    target = np.array([target_ne[0], target_ne[1], pos[2]])
    vel = hold(pos, target, lim, blind=blind)
    vel[2] = land_speed(profile, height_m)
    return vel


def offboard(
    pos: FloatArray, yaw_rad: float, sp: OffboardTarget, lim: Limits, dt_s: float
) -> tuple[FloatArray, float | None]:
    """Velocity and absolute heading command for one offboard setpoint."""
    vel = np.zeros(3)
    if sp.vel_m_s is not None:
        vx, vy, vz = sp.vel_m_s
        if sp.body_frame:
            c, s = math.cos(yaw_rad), math.sin(yaw_rad)
            vx, vy = c * vx - s * vy, s * vx + c * vy
        vel += np.array([vx, vy, vz])
    if sp.pos_ned_m is not None:
        vel += hold(pos, np.array(sp.pos_ned_m), lim)
    yaw_cmd: float | None = None
    if sp.yaw_rad is not None:
        yaw_cmd = sp.yaw_rad
    elif sp.yaw_rate_rad_s is not None and sp.yaw_rate_rad_s != 0.0:
        yaw_cmd = yaw_rad + sp.yaw_rate_rad_s * dt_s
    return saturate(vel, lim), yaw_cmd


def limits_from(params: ParamTable) -> Limits:
    return Limits(
        params.get("MPC_XY_VEL_MAX"), params.get("MPC_Z_VEL_MAX_UP"), params.get("MPC_Z_VEL_MAX_DN")
    )


def land_profile_from(params: ParamTable) -> LandProfile:
    return LandProfile(
        params.get("MPC_Z_VEL_MAX_DN"),
        params.get("MPC_LAND_SPEED"),
        params.get("MPC_LAND_ALT1"),
        params.get("MPC_LAND_ALT2"),
    )
