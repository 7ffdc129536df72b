"""Telemetry messages built from the world and the autopilot: all unit and frame conversions here.

Frames: the world is NED metres from the geodetic origin at mean water level. PX4 reports local
positions relative to its EKF origin (where it powered up: the pad), global positions as
lat/lon·1e7 and AMSL millimetres, velocities in cm/s, angles in rad (or centidegrees where
MAVLink says so). A flat-earth projection around the origin is ample for a few hundred metres.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as apm
from pymavlink.dialects.v20 import common as mavlink2

from sitl_stub.flightcontroller import FlightController
from sitl_stub.geo import euler_to_quaternion, ned_to_geo
from sitl_stub.vehicle import battery_voltage_v
from sitl_stub.world import World

RANGEFINDER_MIN_CM = 10
RANGEFINDER_MAX_CM = 4000
"""A 40 m downward lidar (e.g. a LightWare SF11-class sensor); orientation PITCH_270 = 25."""
RANGEFINDER_ORIENTATION_DOWN = 25
BATTERY_CELLS_MAX = 10
UINT16_UNUSED = 65535
INT16_MAX = 32767
PX4_VERSION = (1 << 24) | (15 << 16) | (0 << 8) | 255
"""AUTOPILOT_VERSION.flight_sw_version: v1.15.0, release (type 255)."""
ARDUCOPTER_VERSION = (4 << 24) | (7 << 16) | (0 << 8) | 0
"""The ArduPilot flavour: 4.7.0-dev (type 0), the ArduCopter measured in docs/FACTS.md §7."""
CAPABILITIES = (
    mavlink2.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | mavlink2.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mavlink2.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
)
"""No MISSION_INT: the stub has no mission protocol. Plus the parameter encoding's bit."""
SENSORS = (
    mavlink2.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mavlink2.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mavlink2.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mavlink2.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | mavlink2.MAV_SYS_STATUS_AHRS
    | mavlink2.MAV_SYS_STATUS_SENSOR_BATTERY
    | mavlink2.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
)
GPS_BIT = mavlink2.MAV_SYS_STATUS_SENSOR_GPS
PREARM_BIT = mavlink2.MAV_SYS_STATUS_PREARM_CHECK


def base_mode(armed: bool, mode_flags: int) -> int:
    """CUSTOM_MODE_ENABLED (MAVSDK decodes the mode only with it, docs/FACTS.md §3),
    STABILIZE, SAFETY_ARMED when armed, and the flavour's own bits for the mode."""
    flags = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink2.MAV_MODE_FLAG_STABILIZE_ENABLED
    if armed:
        flags |= mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
    return flags | mode_flags


class Telemetry:
    """Builds each streamed message (by MAVLink id) from the current state."""

    def __init__(self, world: World, autopilot: FlightController, sysid: int) -> None:
        self.world, self.ap, self.sysid = world, autopilot, sysid
        self._att_prev: tuple[float, float, float, float] | None = None
        self._rates = (0.0, 0.0, 0.0)
        self.builders: dict[int, Callable[[], mavlink2.MAVLink_message]] = {
            0: self.heartbeat,
            1: self.sys_status,
            24: self.gps_raw_int,
            30: self.attitude,
            31: self.attitude_quaternion,
            32: self.local_position_ned,
            33: self.global_position_int,
            132: self.distance_sensor,
            141: self.altitude,
            147: self.battery_status,
            148: self.autopilot_version,
            242: self.home_position,
            245: self.extended_sys_state,
        }
        if autopilot.mav_autopilot == mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA:
            # MAVSDK's set_rate_health asks ArduPilot for this one too (and raises if refused)
            self.builders[apm.MAVLINK_MSG_ID_EKF_STATUS_REPORT] = self.ekf_status_report

    # -- clocks ------------------------------------------------------------------------------
    def boot_ms(self) -> int:
        return int(self.world.t_s * 1000.0)

    def boot_us(self) -> int:
        return int(self.world.t_s * 1e6)

    # -- messages ----------------------------------------------------------------------------
    def heartbeat(self) -> mavlink2.MAVLink_message:
        ap = self.ap
        status = mavlink2.MAV_STATE_ACTIVE if ap.armed else mavlink2.MAV_STATE_STANDBY
        return mavlink2.MAVLink_heartbeat_message(
            mavlink2.MAV_TYPE_QUADROTOR,
            ap.mav_autopilot,
            base_mode(ap.armed, ap.mode_flags()),
            ap.custom_mode(),
            status,
            3,
        )

    def sys_status(self) -> mavlink2.MAVLink_message:
        health = SENSORS
        if self.ap.position_ok():
            health |= GPS_BIT
        if self.ap.prearm_ok():
            health |= PREARM_BIT
        present = SENSORS | GPS_BIT | PREARM_BIT
        v = self.world.vehicle
        volts = float(battery_voltage_v(self.world.params.vehicle, v.battery_frac))
        return mavlink2.MAVLink_sys_status_message(
            present,
            present,
            health,
            0,
            int(volts * 1000),
            self._current_ca(volts),
            round(float(v.battery_frac) * 100),
            0,
            0,
            0,
            0,
            0,
            0,
        )

    def _current_ca(self, volts: float) -> int:
        watts = self.world.params.vehicle.hover_power_w if self.ap.armed else 5.0
        return int(watts / max(volts, 1.0) * 100)

    def battery_status(self) -> mavlink2.MAVLink_message:
        vp, v = self.world.params.vehicle, self.world.vehicle
        frac = float(v.battery_frac)
        volts = float(battery_voltage_v(vp, frac))
        cells = [int(volts * 1000 / vp.battery_cells)] * vp.battery_cells
        cells += [UINT16_UNUSED] * (BATTERY_CELLS_MAX - len(cells))
        used_wh = (1.0 - frac) * vp.battery_capacity_wh
        nominal_v = 3.7 * vp.battery_cells
        state = (
            mavlink2.MAV_BATTERY_CHARGE_STATE_OK
            if frac > 0.15
            else mavlink2.MAV_BATTERY_CHARGE_STATE_LOW
            if frac > 0.07
            else mavlink2.MAV_BATTERY_CHARGE_STATE_CRITICAL
        )
        return mavlink2.MAVLink_battery_status_message(
            0,
            mavlink2.MAV_BATTERY_FUNCTION_ALL,
            mavlink2.MAV_BATTERY_TYPE_LIPO,
            INT16_MAX,
            cells[:BATTERY_CELLS_MAX],
            self._current_ca(volts),
            int(used_wh / nominal_v * 1000),
            int(used_wh * 36),
            round(frac * 100),
            0,
            state,
        )

    def attitude(self) -> mavlink2.MAVLink_message:
        roll, pitch, yaw = self._euler()
        rates = self._body_rates(roll, pitch, yaw)
        return mavlink2.MAVLink_attitude_message(self.boot_ms(), roll, pitch, yaw, *rates)

    def attitude_quaternion(self) -> mavlink2.MAVLink_message:
        roll, pitch, yaw = self._euler()
        q = euler_to_quaternion(roll, pitch, yaw)
        return mavlink2.MAVLink_attitude_quaternion_message(self.boot_ms(), *q, *self._rates)

    def _euler(self) -> tuple[float, float, float]:
        v = self.world.vehicle
        return float(v.roll_rad), float(v.pitch_rad), float(v.yaw_rad)

    def _body_rates(self, roll: float, pitch: float, yaw: float) -> tuple[float, float, float]:
        """Finite differences between ATTITUDE messages (good enough for a display)."""
        t = self.world.t_s
        if self._att_prev is not None and t > self._att_prev[0]:
            t0, r0, p0, y0 = self._att_prev
            dt = t - t0
            dyaw = math.remainder(yaw - y0, 2 * math.pi)
            self._rates = ((roll - r0) / dt, (pitch - p0) / dt, dyaw / dt)
        self._att_prev = (t, roll, pitch, yaw)
        return self._rates

    def local_position_ned(self) -> mavlink2.MAVLink_message:
        v = self.world.vehicle
        x, y, z = (float(c) for c in v.pos_m - self.ap.ekf_origin_ned_m)
        vx, vy, vz = (float(c) for c in v.vel_m_s)
        return mavlink2.MAVLink_local_position_ned_message(self.boot_ms(), x, y, z, vx, vy, vz)

    def global_position_int(self) -> mavlink2.MAVLink_message:
        v = self.world.vehicle
        g = ned_to_geo(self.world, *(float(c) for c in v.pos_m))
        rel_mm = int(self.ap.relative_altitude_m() * 1000)
        vel = [round(float(c) * 100) for c in v.vel_m_s]
        return mavlink2.MAVLink_global_position_int_message(
            self.boot_ms(),
            int(g.lat_deg * 1e7),
            int(g.lon_deg * 1e7),
            int(g.alt_amsl_m * 1000),
            rel_mm,
            *vel,
            self._heading_cdeg(),
        )

    def _heading_cdeg(self) -> int:
        return int(math.degrees(float(self.world.vehicle.yaw_rad)) % 360.0 * 100) % 36000

    def gps_raw_int(self) -> mavlink2.MAVLink_message:
        v = self.world.vehicle
        g = ned_to_geo(self.world, *(float(c) for c in v.pos_m))
        ok = self.ap.position_ok()
        speed = int(math.hypot(float(v.vel_m_s[0]), float(v.vel_m_s[1])) * 100)
        cog = int(math.degrees(math.atan2(float(v.vel_m_s[1]), float(v.vel_m_s[0]))) % 360 * 100)
        return mavlink2.MAVLink_gps_raw_int_message(
            self.boot_us(),
            mavlink2.GPS_FIX_TYPE_3D_FIX if ok else mavlink2.GPS_FIX_TYPE_NO_FIX,
            int(g.lat_deg * 1e7),
            int(g.lon_deg * 1e7),
            int(g.alt_amsl_m * 1000),
            80 if ok else UINT16_UNUSED,
            120 if ok else UINT16_UNUSED,
            speed,
            cog % 36000,
            12 if ok else 0,
        )

    def altitude(self) -> mavlink2.MAVLink_message:
        amsl = self.world.params.origin_alt_m + self.world.altitude_m()
        local = float(self.ap.ekf_origin_ned_m[2] - self.world.vehicle.pos_m[2])
        return mavlink2.MAVLink_altitude_message(
            self.boot_us(),
            amsl,
            amsl,
            local,
            self.ap.relative_altitude_m(),
            math.nan,
            self.world.height_above_surface_m(),
        )

    def ekf_status_report(self) -> mavlink2.MAVLink_message:
        """ArduPilot's estimator health (ardupilotmega dialect): all good while the position
        is, only attitude and vertical velocity during a position loss."""
        flags = apm.EKF_ATTITUDE | apm.EKF_VELOCITY_VERT | apm.EKF_POS_VERT_ABS
        if self.ap.position_ok():
            flags |= (
                apm.EKF_VELOCITY_HORIZ
                | apm.EKF_POS_HORIZ_REL
                | apm.EKF_POS_HORIZ_ABS
                | apm.EKF_PRED_POS_HORIZ_REL
                | apm.EKF_PRED_POS_HORIZ_ABS
            )
        return apm.MAVLink_ekf_status_report_message(flags, 0.1, 0.1, 0.1, 0.1, 0.0, 0.0)

    def extended_sys_state(self) -> mavlink2.MAVLink_message:
        return mavlink2.MAVLink_extended_sys_state_message(
            mavlink2.MAV_VTOL_STATE_UNDEFINED, int(self.ap.landed_state())
        )

    def home_position(self) -> mavlink2.MAVLink_message:
        h = self.ap.home_ned_m
        g = ned_to_geo(self.world, float(h[0]), float(h[1]), float(h[2]))
        x, y, z = (float(c) for c in h - self.ap.ekf_origin_ned_m)
        return mavlink2.MAVLink_home_position_message(
            int(g.lat_deg * 1e7),
            int(g.lon_deg * 1e7),
            int(g.alt_amsl_m * 1000),
            x,
            y,
            z,
            [1.0, 0.0, 0.0, 0.0],
            0.0,
            0.0,
            0.0,
            self.boot_us(),
        )

    def distance_sensor(self) -> mavlink2.MAVLink_message:
        cm = self.world.height_above_surface_m() * 100.0
        valid = RANGEFINDER_MIN_CM <= cm <= RANGEFINDER_MAX_CM
        current = int(min(max(cm, RANGEFINDER_MIN_CM), RANGEFINDER_MAX_CM))
        return mavlink2.MAVLink_distance_sensor_message(
            self.boot_ms(),
            RANGEFINDER_MIN_CM,
            RANGEFINDER_MAX_CM,
            current,
            mavlink2.MAV_DISTANCE_SENSOR_LASER,
            0,
            RANGEFINDER_ORIENTATION_DOWN,
            255,
            signal_quality=100 if valid else 1,
        )

    def autopilot_version(self) -> mavlink2.MAVLink_message:
        return mavlink2.MAVLink_autopilot_version_message(
            CAPABILITIES
            | (
                mavlink2.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
                if self.ap.params.bytewise
                else mavlink2.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
            ),
            PX4_VERSION if self.ap.params.bytewise else ARDUCOPTER_VERSION,
            0,
            0,
            0,
            list(b"sitlstub"),
            [0] * 8,
            [0] * 8,
            0,
            0,
            0x5354554200 + self.sysid,
        )

    def statustext(self, severity: int, text: str) -> list[mavlink2.MAVLink_message]:
        """One STATUSTEXT, or chunks of 50 bytes sharing an id if the text is longer."""
        raw = text.encode("utf-8", "replace")
        if len(raw) <= 50:
            return [mavlink2.MAVLink_statustext_message(severity, raw)]
        msg_id = (self.boot_ms() % 65535) + 1
        chunks = [raw[i : i + 50] for i in range(0, len(raw), 50)]
        return [
            mavlink2.MAVLink_statustext_message(severity, c, msg_id, i)
            for i, c in enumerate(chunks)
        ]
