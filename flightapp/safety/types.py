"""Values that cross the safety boundary: what the vehicle reports, what the mission proposes and
what the supervisor decides. Plain frozen dataclasses and enums; no I/O, no clock.

Frame of the setpoint. ``VelocitySetpoint`` is NED (north, east, down, absolute yaw), because:

- the geofence predicts and clamps in NED around home, and the setpoint that was checked is then
  exactly the one that is sent (no rotation by a heading that may have moved in between);
- MAVSDK resends the last setpoint forever (docs/FACTS.md §4): a resent NED velocity keeps its
  direction over the ground, a body one turns with any yaw drift and leaves the clamped sector;
- MAVSDK ``set_velocity_ned`` takes an absolute yaw, and ArduPilot turns to that yaw (it faces
  north if given 0), so the setpoint carries the heading to hold.

The policy speaks the camera's body frame (``HorizontalVelocity``: forward, right);
``VelocitySetpoint.from_body`` / ``from_horizontal`` convert with the current heading, and
``to_body`` converts back for logs.
"""

from __future__ import annotations

import math
from collections.abc import Collection
from dataclasses import dataclass
from enum import StrEnum
from typing import Protocol

from flightapp.policy.interface import HorizontalVelocity


class Clock(Protocol):
    """Monotonic seconds; ``time.monotonic`` in flight, a fake in tests."""

    def __call__(self) -> float: ...


class SafetyAction(StrEnum):
    """What the vehicle adapter does with a decision."""

    CONTINUE = "continue"
    """Send the setpoint (the proposal, possibly clamped); None outside offboard: send nothing."""
    STOP = "stop"
    """Send zero velocity; stay in offboard."""
    CLIMB_SEARCH = "climb_search"
    """Stop horizontally and climb toward the search altitude (the paper's re-acquire step)."""
    HOLD = "hold"
    """Leave offboard for the autopilot's hold (PX4 AUTO_LOITER, ArduPilot BRAKE)."""
    RETURN = "return"
    """Return to launch (the autopilot's RTL)."""
    LAND = "land"
    """The autopilot's land; only ever chosen over the deck in the final descent."""
    RELEASE = "release"
    """Someone else has the vehicle: send nothing more, ever, in this flight."""
    DISARM = "disarm"
    """On the deck after touchdown (or already disarmed there)."""

    @property
    def commands_offboard(self) -> bool:
        """True for the actions that keep (or may keep) streaming offboard setpoints."""
        return self in _OFFBOARD_ACTIONS

    @property
    def hands_over(self) -> bool:
        """True if the decision gives the vehicle to an autopilot mode."""
        return self in _HANDOVER_SEVERITY

    @property
    def severity(self) -> int:
        """Order among handovers (HOLD 1 < RETURN 2 < LAND 3); 0 for the others."""
        return _HANDOVER_SEVERITY.get(self, 0)


_OFFBOARD_ACTIONS = frozenset({SafetyAction.CONTINUE, SafetyAction.STOP, SafetyAction.CLIMB_SEARCH})
_HANDOVER_SEVERITY = {SafetyAction.HOLD: 1, SafetyAction.RETURN: 2, SafetyAction.LAND: 3}

HANDOVER_MODES = {
    SafetyAction.HOLD: "HOLD",
    SafetyAction.RETURN: "RETURN_TO_LAUNCH",
    SafetyAction.LAND: "LAND",
}
"""MAVSDK FlightMode names our own handovers show as (ArduPilot BRAKE and LOITER are "HOLD"):
accepted by the pilot rule from the moment we hand over, whatever the mission still expects.
They are also the modes PX4's offboard-loss and data-link-loss failsafes switch to under our
preflight (``COM_OBL_RC_ACT`` 3, 4, 5; ``NAV_DLL_ACT`` 1, 2, 3), and ArduCopter's GCS failsafe's
RTL and LAND."""
MODE_ACTIONS = {mode: action for action, mode in HANDOVER_MODES.items()}


class Phase(StrEnum):
    """Where the mission is; tells the supervisor which rules apply."""

    GROUND = "ground"
    """Before takeoff (arming included): nothing is commanded."""
    TAKEOFF = "takeoff"
    """The autopilot climbs; we command nothing, but watch."""
    ACQUIRE = "acquire"
    """Offboard: searching for the boat at the search altitude."""
    DESCEND = "descend"
    """Offboard: tracking the boat and descending."""
    TOUCHDOWN = "touchdown"
    """Offboard: the last metres; judged exactly like DESCEND (height decides, not the name)."""

    @property
    def offboard(self) -> bool:
        return self in (Phase.ACQUIRE, Phase.DESCEND, Phase.TOUCHDOWN)

    @property
    def landing(self) -> bool:
        return self in (Phase.DESCEND, Phase.TOUCHDOWN)


class Rule(StrEnum):
    """The rule that made a decision (for the log)."""

    PILOT = "pilot"
    TOUCHDOWN = "touchdown"
    LINK = "link"
    SETPOINT = "setpoint"
    NAN_GUARD = "nan_guard"
    ESTIMATOR = "estimator"
    BATTERY = "battery"
    GEOFENCE = "geofence"
    CAMERA = "camera"
    TARGET = "target"
    LIMITS = "limits"
    NOMINAL = "nominal"
    WATCHDOG = "watchdog"
    SHUTDOWN = "shutdown"
    TIMEOUT = "timeout"
    CONFLICT = "conflict"
    """Telemetry from two vehicles with one system id."""
    FAULT = "fault"
    """An exception inside a control tick (a programming error or a broken part)."""


@dataclass(frozen=True)
class VehicleSnapshot:
    """What the telemetry cache knows at ``t_s``. Built by the vehicle adapter; never validated
    on construction (telemetry may hold NaN before the first message): the supervisor treats
    NaN/inf as "unknown" and judges on the safe side."""

    t_s: float
    """Monotonic time the snapshot was taken, from the same injected clock as the supervisor."""
    position_ned_m: tuple[float, float, float]
    """Relative to home (ArduPilot's local frame is relative to the EKF origin: subtract home)."""
    velocity_ned_m_s: tuple[float, float, float]
    heading_deg: float | None
    """Yaw, degrees clockwise from north; None or NaN if unknown."""
    height_m: float | None
    """Height above what is below (rangefinder if fresh, else the local position above home, never
    the relative altitude: ``TelemetryCache.height_m``); None: unknown."""
    armed: bool
    flight_mode: str
    """MAVSDK ``FlightMode.name``: "OFFBOARD", "HOLD", "POSCTL"; ArduPilot GUIDED is "OFFBOARD"."""
    in_air: bool
    landed: bool
    """The adapter's touchdown signal: landed state ON_GROUND (or its own rangefinder fusion)."""
    battery_frac: float | None
    """Remaining charge 0..1; None if unknown."""
    battery_v: float | None
    position_ok: bool
    """Local and global position estimates healthy (MAVSDK health)."""
    home_ok: bool
    link_ok: bool
    """MAVSDK ``is_connected`` (goes False ≈3 s after the last heartbeat)."""
    telemetry_age_s: float
    """Age of the newest position/velocity message at ``t_s``; large = stale."""
    heartbeat_age_s: float
    """Age of the newest vehicle HEARTBEAT at ``t_s``."""
    telemetry_conflict: str | None = None
    """Recent telemetry no single vehicle could have sent (positions that jump, armed or mode
    flip-flopping): two vehicles with one system id. None: none seen lately."""
    failsafe_said_t: float = -math.inf
    """When (same clock as ``t_s``) the autopilot last announced a failsafe of its own in a
    STATUSTEXT (``safety.pilot.FAILSAFE_TEXTS``); -inf: never."""
    failsafe_hold_s: float = 0.0
    """The hold that announcement said comes before the failsafe's action (PX4's "entering
    Hold for N seconds"); 0: none said."""

    @property
    def altitude_m(self) -> float:
        """Altitude above home (up positive)."""
        return -self.position_ned_m[2]


@dataclass(frozen=True)
class VelocitySetpoint:
    """An offboard velocity in NED, with the absolute yaw to hold (see the module docstring)."""

    north_m_s: float
    east_m_s: float
    down_m_s: float
    yaw_deg: float | None = None
    """Absolute heading to hold; None = the adapter keeps the current heading."""

    @classmethod
    def zero(cls, yaw_deg: float | None = None) -> VelocitySetpoint:
        return cls(0.0, 0.0, 0.0, yaw_deg)

    @classmethod
    def from_body(
        cls,
        forward_m_s: float,
        right_m_s: float,
        down_m_s: float,
        heading_deg: float,
        yaw_deg: float | None = None,
    ) -> VelocitySetpoint:
        """Rotate a level-body velocity by ``heading_deg``; hold that heading unless ``yaw_deg``
        is given. A NaN heading gives a NaN setpoint, which the supervisor's NaN guard stops."""
        psi = math.radians(heading_deg)
        c, s = math.cos(psi), math.sin(psi)
        return cls(
            north_m_s=forward_m_s * c - right_m_s * s,
            east_m_s=forward_m_s * s + right_m_s * c,
            down_m_s=down_m_s,
            yaw_deg=heading_deg if yaw_deg is None else yaw_deg,
        )

    @classmethod
    def from_horizontal(
        cls, velocity: HorizontalVelocity, down_m_s: float, heading_deg: float
    ) -> VelocitySetpoint:
        """The controller's output plus the mission's constant descent, holding the heading."""
        return cls.from_body(velocity.forward_m_s, velocity.right_m_s, down_m_s, heading_deg)

    def to_body(self, heading_deg: float) -> tuple[float, float]:
        """(forward, right) in the level body frame at ``heading_deg``."""
        psi = math.radians(heading_deg)
        c, s = math.cos(psi), math.sin(psi)
        return (self.north_m_s * c + self.east_m_s * s, -self.north_m_s * s + self.east_m_s * c)

    @property
    def horizontal_speed_m_s(self) -> float:
        return math.hypot(self.north_m_s, self.east_m_s)

    def is_finite(self) -> bool:
        values = [self.north_m_s, self.east_m_s, self.down_m_s]
        if self.yaw_deg is not None:
            values.append(self.yaw_deg)
        return all(isinstance(v, int | float) and math.isfinite(v) for v in values)


@dataclass(frozen=True)
class Verdict:
    """One rule's opinion for this tick; the supervisor arbitrates between them."""

    rule: Rule
    action: SafetyAction
    reason: str


@dataclass(frozen=True)
class SafetyDecision:
    """What to do this tick. STOP and CLIMB_SEARCH always carry a setpoint; HOLD, RETURN, LAND,
    RELEASE and DISARM never do; CONTINUE carries one in the offboard phases and None where
    there is nothing to send (GROUND, TAKEOFF: the autopilot flies)."""

    action: SafetyAction
    setpoint: VelocitySetpoint | None
    reason: str
    rule: Rule

    def __post_init__(self) -> None:
        needs = self.action in (SafetyAction.STOP, SafetyAction.CLIMB_SEARCH)
        forbids = not self.action.commands_offboard
        if (needs and self.setpoint is None) or (forbids and self.setpoint is not None):
            raise ValueError(
                f"{self.action.name} decision with setpoint={self.setpoint!r}: STOP and "
                "CLIMB_SEARCH carry a setpoint, the autopilot and terminal actions none"
            )


def normalize_modes(modes: str | Collection[str]) -> frozenset[str]:
    """``"offboard"`` or ``{"TAKEOFF", "HOLD"}`` → upper-case names."""
    items = [modes] if isinstance(modes, str) else list(modes)
    return frozenset(m.strip().upper() for m in items if m.strip())


def finite_or_none(value: float | None) -> float | None:
    """``value`` if it is a finite number, else None (NaN/inf telemetry means "unknown")."""
    if value is None or isinstance(value, bool) or not isinstance(value, int | float):
        return None
    return float(value) if math.isfinite(value) else None
