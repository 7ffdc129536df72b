"""Multirotor kinematics: a velocity-controlled vehicle with first-order response, tilt and battery.

The model is what an offboard application sees of a PX4/ArduPilot multirotor under its own velocity
controller: the ground velocity follows the commanded velocity with a first-order lag (time constant
``tau_s``), the acceleration is limited by the tilt the attitude controller allows, and the vehicle
tilts to produce that acceleration (so a body-fixed camera tilts as a real one does). Wind acts
through drag on the air-relative velocity; the controller's integrator learns the slow part of the
wind (``wind_est_m_s``) so a steady wind costs only a tilt, while gusts push the vehicle off track.

Frames: local NED in metres with the origin at the geodetic origin of the world; z is down, so
altitude is ``-pos_m[..., 2]``. Every function works on arrays with any leading batch shape, so the
training environment can step many vehicles at once.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

GRAVITY_M_S2 = 9.80665

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class VehicleParams:
    """Physical and controller limits of the simulated multirotor."""

    tau_s: float = 0.25
    """Velocity response time constant (docs/FACTS.md: 3 s at 2 m/s moved 5.46 m: about 0.25 s)."""
    max_tilt_rad: float = np.deg2rad(35.0)
    """Tilt limit of the thrust vector (PX4 MPC_TILTMAX_AIR); it bounds horizontal acceleration."""
    max_accel_up_m_s2: float = 4.0
    """Vertical acceleration limit either way."""
    max_speed_h_m_s: float = 12.0
    max_climb_m_s: float = 3.0
    max_descent_m_s: float = 1.5
    max_yaw_rate_rad_s: float = np.deg2rad(90.0)
    drag_per_s: float = 0.3
    """Linear drag coefficient on air-relative velocity (acceleration per m/s of relative wind)."""
    wind_integrator_tau_s: float = 3.0
    """How fast the velocity controller's integrator absorbs a change of wind."""
    battery_capacity_wh: float = 80.0
    hover_power_w: float = 350.0
    """Electrical power in hover; more with acceleration and climb."""
    battery_cells: int = 4


@dataclass(frozen=True)
class VehicleState:
    """State of one vehicle (or a batch: each array has a leading batch shape)."""

    pos_m: FloatArray
    """Position NED (m), shape (..., 3)."""
    vel_m_s: FloatArray
    """Ground velocity NED (m/s), shape (..., 3)."""
    yaw_rad: FloatArray
    """Heading, radians clockwise from north, shape (...)."""
    roll_rad: FloatArray
    pitch_rad: FloatArray
    wind_est_m_s: FloatArray
    """The controller's integrator state: the wind it has learned to lean into, shape (..., 3)."""
    battery_frac: FloatArray
    """Remaining charge, 0..1, shape (...)."""


def initial_vehicle(
    pos_m: tuple[float, float, float] = (0.0, 0.0, 0.0), yaw_rad: float = 0.0
) -> VehicleState:
    """A vehicle at rest at ``pos_m`` with a full battery."""
    return VehicleState(
        pos_m=np.array(pos_m, dtype=np.float64),
        vel_m_s=np.zeros(3),
        yaw_rad=np.asarray(yaw_rad, dtype=np.float64),
        roll_rad=np.asarray(0.0),
        pitch_rad=np.asarray(0.0),
        wind_est_m_s=np.zeros(3),
        battery_frac=np.asarray(1.0),
    )


def wrap_angle(a: FloatArray | float) -> FloatArray:
    """Wrap an angle to (-pi, pi]."""
    return np.asarray(np.pi - np.mod(np.pi - np.asarray(a), 2.0 * np.pi))


def clamp_command(params: VehicleParams, vel_cmd_m_s: FloatArray) -> FloatArray:
    """Limit a commanded NED velocity to what the vehicle's controller accepts."""
    cmd = np.array(vel_cmd_m_s, dtype=np.float64)
    h = np.linalg.norm(cmd[..., :2], axis=-1, keepdims=True)
    scale = np.minimum(1.0, params.max_speed_h_m_s / np.maximum(h, 1e-9))
    cmd[..., :2] *= scale
    cmd[..., 2] = np.clip(cmd[..., 2], -params.max_climb_m_s, params.max_descent_m_s)
    return cmd


def controller_accel(
    params: VehicleParams, state: VehicleState, vel_cmd_m_s: FloatArray
) -> FloatArray:
    """Acceleration the vehicle's own controller asks of the thrust vector (before drag)."""
    cmd = clamp_command(params, vel_cmd_m_s)
    want = (cmd - state.vel_m_s) / params.tau_s
    want = want - params.drag_per_s * (state.wind_est_m_s - state.vel_m_s)
    want[..., 2] = np.clip(want[..., 2], -params.max_accel_up_m_s2, params.max_accel_up_m_s2)
    # The tilt limit applies to the thrust vector: less lift (a descent) leaves less sideways.
    h = np.linalg.norm(want[..., :2], axis=-1, keepdims=True)
    h_max = (GRAVITY_M_S2 - want[..., 2:3]) * np.tan(params.max_tilt_rad)
    want[..., :2] *= np.minimum(1.0, h_max / np.maximum(h, 1e-9))
    return want


def tilt_from_accel(
    accel_ctrl_m_s2: FloatArray, yaw_rad: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Roll and pitch that point the thrust along the controller's acceleration.

    Thrust (per unit mass) is ``a_ctrl - g·ẑ``; in the yaw-rotated frame its forward component needs
    nose-down pitch (negative) and its right component right roll (positive).
    """
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    a_n, a_e, a_d = accel_ctrl_m_s2[..., 0], accel_ctrl_m_s2[..., 1], accel_ctrl_m_s2[..., 2]
    fwd = c * a_n + s * a_e
    right = -s * a_n + c * a_e
    lift = GRAVITY_M_S2 - a_d
    pitch = -np.arctan2(fwd, lift)
    roll = np.arctan2(right * np.cos(pitch), lift)
    return roll, pitch


def step_vehicle(
    params: VehicleParams,
    state: VehicleState,
    vel_cmd_m_s: FloatArray,
    yaw_cmd_rad: FloatArray | float | None,
    wind_m_s: FloatArray,
    dt_s: float,
    *,
    motors_on: bool | NDArray[np.bool_] = True,
) -> VehicleState:
    """Advance one vehicle (or a batch) by ``dt_s`` under a velocity command and a wind.

    ``yaw_cmd_rad`` is an absolute heading (None keeps the heading); the yaw rate is limited. With
    ``motors_on`` False the vehicle falls freely (it is the caller's job to stop it at a surface).
    """
    wind = np.asarray(wind_m_s, dtype=np.float64)
    a_ctrl = controller_accel(params, state, vel_cmd_m_s)
    drag = params.drag_per_s * (wind - state.vel_m_s)
    accel = a_ctrl + drag
    on = np.asarray(motors_on)
    if not np.all(on):
        falling = drag + np.array([0.0, 0.0, GRAVITY_M_S2])
        accel = np.where(on[..., None], accel, falling)
        a_ctrl = np.where(on[..., None], a_ctrl, 0.0)
    vel = state.vel_m_s + accel * dt_s
    pos = state.pos_m + 0.5 * (state.vel_m_s + vel) * dt_s

    if yaw_cmd_rad is None:
        yaw = state.yaw_rad
    else:
        err = wrap_angle(np.asarray(yaw_cmd_rad) - state.yaw_rad)
        max_step = params.max_yaw_rate_rad_s * dt_s
        yaw = wrap_angle(state.yaw_rad + np.clip(err, -max_step, max_step))
    roll, pitch = tilt_from_accel(a_ctrl, yaw)

    alpha = min(1.0, dt_s / params.wind_integrator_tau_s)
    wind_est = state.wind_est_m_s + alpha * (wind - state.wind_est_m_s)

    power_w = params.hover_power_w * (1.0 + 0.15 * np.linalg.norm(a_ctrl, axis=-1))
    power_w = np.where(on, power_w, 0.0)
    used = power_w * dt_s / 3600.0 / params.battery_capacity_wh
    battery = np.clip(state.battery_frac - used, 0.0, 1.0)
    return VehicleState(pos, vel, yaw, roll, pitch, wind_est, battery)


def battery_voltage_v(params: VehicleParams, battery_frac: FloatArray | float) -> FloatArray:
    """Pack voltage of a LiPo: 3.5 V per cell empty, 4.2 V full, linear in between."""
    return np.asarray(params.battery_cells * (3.5 + 0.7 * np.asarray(battery_frac)))


def body_to_ned(roll_rad: float, pitch_rad: float, yaw_rad: float) -> FloatArray:
    """Rotation matrix from the body frame (FRD) to NED, ZYX Euler angles."""
    cr, sr = np.cos(roll_rad), np.sin(roll_rad)
    cp, sp = np.cos(pitch_rad), np.sin(pitch_rad)
    cy, sy = np.cos(yaw_rad), np.sin(yaw_rad)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def hold_on_surface(
    state: VehicleState, surface_pos_m: FloatArray, surface_vel_m_s: FloatArray
) -> VehicleState:
    """The vehicle resting on a surface: it moves with it and is level with it (roll/pitch 0)."""
    return replace(
        state,
        pos_m=np.array(surface_pos_m, dtype=np.float64),
        vel_m_s=np.array(surface_vel_m_s, dtype=np.float64),
        roll_rad=np.zeros_like(state.roll_rad),
        pitch_rad=np.zeros_like(state.pitch_rad),
    )
