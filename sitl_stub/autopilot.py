"""PX4-like flight modes and failsafes on the shared World: pure logic, no I/O, no wall clock.

The autopilot turns its mode into a velocity command and a heading for ``World.step``; the world's
sim time is its only clock. The MAVLink side calls the ``request_*`` methods and reads the state.

Modes (arrows are what moves the autopilot between them by itself)::

    disarmed ──arm──► (current mode, usually AUTO_LOITER "Hold")
    AUTO_TAKEOFF ──within NAV_MC_ALT_RAD of MIS_TAKEOFF_ALT──► AUTO_LOITER
    OFFBOARD ──no setpoint for COM_OF_LOSS_T──► COM_OBL_RC_ACT (POSCTL/ALTCTL/MANUAL, RTL, LAND,
                                                 AUTO_LOITER, terminate, disarm)
    any, airborne ──no GCS/companion heartbeat for COM_DL_LOSS_T (NAV_DLL_ACT ≠ 0)──► NAV_DLL_ACT
    OFFBOARD/AUTO_* ──position estimate lost──► AUTO_LAND (blind: no horizontal control)
    AUTO_RTL: CLIMB ─► RETURN ─► DESCEND ─► LAND (one mode, four phases); entered while
            landed: IDLE on the ground (PX4 does not take off again for a Return)
    armed, landed ──COM_DISARM_LAND (after a flight) / COM_DISARM_PRFLT (before)──► disarmed

"Landed" is the land detector's: ground contact held for ``land_detect_s`` (drawn per world seed
from ``LAND_DETECT_S``). Until then the landed state stays LANDING/IN_AIR, a disarm command is
refused and COM_DISARM_LAND does not count (docs/FACTS.md §7: ≈ 14 s from a land command at
5–6 m to "landed" on PX4 SIH).

POSCTL/ALTCTL/MANUAL/ACRO/STABILIZED are RC modes. With a pilot on the sticks (an RC mode chosen by
the pilot's switch, the PILOT_MODE fault) they behave as centred sticks in POSCTL: hold the
position where they were entered. Without RC (an offboard-loss failsafe with ``COM_OBL_RC_ACT``
0/1/2) PX4 cannot run them: it descends at ``BLIND_DESCENT_M_S`` without position hold, drifting
with the wind (docs/FACTS.md §7).

A failsafe keeps the user's mode (OFFBOARD, or Hold) as the intended one (PX4's
``user_intended_mode``). Offboard and position loss are mode fallbacks: once their condition
clears (a setpoint arrives again, the estimate is back) the vehicle returns to the intended mode
by itself; a data-link action stays until a mode change or a disarm (docs/FACTS.md §7, "PX4's
offboard-loss action is a mode fallback"). After a disarm the intended mode shows again: after a
landing in OFFBOARD, or after a failsafe that interrupted it, PX4 is back in OFFBOARD with the
offboard signal lost, and refuses to arm until the mode changes (docs/FACTS.md §7, "after a
landing in offboard").
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sitl_stub import guidance
from sitl_stub.baro import RelativeAltitudeError
from sitl_stub.failsafes import FailsafeInputs, FailsafeMonitor, Trigger
from sitl_stub.guidance import OffboardTarget
from sitl_stub.modes import (
    ACTION_MODES,
    OFFBOARD_LOSS_ACTIONS,
    PILOT_MODES,
    FailsafeAction,
    FlightMode,
    LandedState,
)
from sitl_stub.params import ParamTable
from sitl_stub.precland import Px4PrecLand, px4_fix
from sitl_stub.rtl import Rtl
from sitl_stub.world import LIFTOFF_CLIMB_M_S, Contact, World

FloatArray = NDArray[np.float64]

OFFBOARD_ENTRY_FRESH_S = 0.5
"""DO_SET_MODE OFFBOARD is refused unless a setpoint arrived this recently (docs/FACTS.md §3)."""
MIN_ARM_BATTERY_FRAC = 0.10
"""PX4 refuses to arm below its critical battery level."""
BLIND_DESCENT_M_S = 0.6
"""An RC mode without RC: PX4 descended at about 0.6 m/s with no position hold (PX4 SIH)."""
NEEDS_POSITION = frozenset(
    {
        FlightMode.AUTO_LOITER,
        FlightMode.AUTO_RTL,
        FlightMode.AUTO_LAND,
        FlightMode.AUTO_PRECLAND,
        FlightMode.AUTO_MISSION,
        FlightMode.AUTO_TAKEOFF,
        FlightMode.OFFBOARD,
    }
)
"""Modes that cannot run without a position estimate (PX4 ``ModeUtil/mode_requirements.cpp``:
local position, relaxed for Land; OFFBOARD velocity setpoints need the local velocity). Armed, a
request for one is refused and the intended mode stays (``UserModeIntention::change`` checks
``canRun``): in a position loss PX4 refuses Hold, Return and Land alike (docs/FACTS.md §7)."""
RESUMABLE_MODES = frozenset({FlightMode.OFFBOARD, FlightMode.AUTO_LOITER, FlightMode.AUTO_RTL})
"""The user's modes a failsafe remembers and returns to (the app flies OFFBOARD and hands over
HOLD or RETURN; an RTL resumed starts its phases again from where the vehicle is); any other
mode a failsafe interrupts is not resumed (PX4 would; not modelled)."""
LAND_DETECT_S = (1.0, 6.0)
"""Ground contact → PX4's "landed", drawn per world seed in this range. PX4's land detector needs
its three stages (ground contact, maybe landed, landed) to hold for LNDMC_TRIG_TIME, 1 s by
default; on PX4 SIH a land command at 5–6 m gave "landed" after ≈ 14 s (docs/FACTS.md §7), of
which the stub's own descent at PX4's default land speeds takes 7.2–8.4 s: ≈ 6 s from contact.
Which part of the 14 s was PX4's descent and which its detector was not measured; the range
spans the documented 1 s and the measured ≈ 6 s."""


FAILSAFE_TEXT = "Failsafe activated"
"""How PX4 begins the CRITICAL STATUSTEXT of a failsafe of its own (commander's failsafe
framework, ``notifyUser``: "Failsafe activated", or "Failsafe activated: entering Hold for N
seconds"; the cause and action go in an EVENT, which the stub adds to the text instead).
docs/FACTS.md §7; the app tells the autopilot's failsafe from a pilot by it."""


class Severity(enum.IntEnum):
    """MAV_SEVERITY of the STATUSTEXT an event becomes."""

    CRITICAL = 2
    WARNING = 4
    NOTICE = 5
    INFO = 6


@dataclass(frozen=True)
class Event:
    """Something the operator should hear about (a STATUSTEXT, a line in the event log)."""

    t_s: float
    kind: str
    text: str
    severity: Severity = Severity.INFO
    mode: str = ""


@dataclass(frozen=True)
class Verdict:
    """A command's outcome: accepted, or refused with the reason (sent as STATUSTEXT)."""

    ok: bool
    reason: str = ""


ACCEPTED = Verdict(True)


MAV_AUTOPILOT_PX4 = 12
MODE_FLAG_AUTO, MODE_FLAG_GUIDED = 4, 8
LINK_PEER_TYPES = frozenset({6, 18})
"""MAV_TYPE_GCS and MAV_TYPE_ONBOARD_CONTROLLER: their heartbeats keep the data link alive. (PX4
counts only GCS heartbeats for NAV_DLL_ACT; the stub also counts a companion such as our app.)"""


class Autopilot:
    """One vehicle's flight controller: mode, arming, failsafes, home, stepping the world."""

    mav_autopilot = MAV_AUTOPILOT_PX4

    def __init__(self, world: World, params: ParamTable, warmup_s: float = 1.0) -> None:
        self.world = world
        self.params = params
        self.warmup_s = warmup_s
        self.armed = False
        self.mode = FlightMode.AUTO_LOITER
        self.revision = 0
        """Bumped on every arm/mode change, so the link can send a HEARTBEAT at once."""
        self.ekf_origin_ned_m = world.vehicle.pos_m.copy()
        self.home_ned_m = world.vehicle.pos_m.copy()
        self.home_revision = 0
        """Bumped when home moves (on arming), so the link can send HOME_POSITION at once."""
        self.events: list[Event] = []
        self.setpoint: OffboardTarget | None = None
        self.setpoint_t_s = -math.inf
        self.setpoints_received = 0
        """Offboard setpoints received in any mode (the ground truth of "who kept commanding")."""
        self.setpoints_in_offboard = 0
        """...of which arrived while in OFFBOARD, i.e. were followed."""
        self.gcs_heartbeat_t_s: float | None = None
        self.position_lost_until_s = 0.0
        self.cruise_override_m_s: float | None = None
        """DO_CHANGE_SPEED: horizontal speed in auto modes instead of MPC_XY_CRUISE."""
        self._target = world.vehicle.pos_m.copy()
        self.rtl = Rtl(params)
        self.precland = Px4PrecLand(params)
        self._took_off = False
        self._landed_t_s: float | None = None
        self.failsafes = FailsafeMonitor(params)
        self.relative_alt_error = RelativeAltitudeError(world.params.seed)
        rng = np.random.default_rng([world.params.seed, 0x1A4D])
        self.land_detect_s = float(rng.uniform(*LAND_DETECT_S))
        self._contact_since_s: float | None = -math.inf
        """Since when the vehicle has been on a surface (None: in the air)."""
        self._cmd = np.zeros(3)
        self.rc_present = False
        """A pilot with sticks: set once an RC mode switch has come from the pilot."""
        self._intended: FlightMode | None = None
        """The user's mode while a failsafe shows another (None: the mode shown is the user's)."""
        self._fallback = False
        """The failsafe shown is a mode fallback: it ends when its condition clears."""

    # -- queries --------------------------------------------------------------------------
    @property
    def t_s(self) -> float:
        return self.world.t_s

    @property
    def mode_name(self) -> str:
        return self.mode.name

    def custom_mode(self) -> int:
        """HEARTBEAT.custom_mode: ``main << 16 | sub << 24`` (docs/FACTS.md §3)."""
        return self.mode.custom_mode

    def mode_flags(self) -> int:
        """MAV_MODE_FLAG bits beyond custom/stabilize/armed: AUTO and GUIDED in auto modes."""
        auto = self.mode.main == 4 or self.mode == FlightMode.OFFBOARD
        return MODE_FLAG_AUTO | MODE_FLAG_GUIDED if auto else 0

    def position_ok(self) -> bool:
        return self.t_s >= self.warmup_s and self.t_s >= self.position_lost_until_s

    def arm_refusal(self) -> str | None:
        """Why arming would be refused now (None: it would be accepted)."""
        if self.t_s < self.warmup_s:
            return "GPS not ready (estimator warming up)"
        if not self.position_ok():
            return "no valid global position"
        if float(self.world.vehicle.battery_frac) < MIN_ARM_BATTERY_FRAC:
            return "battery too low"
        if self.world.contact == Contact.WATER:
            return "vehicle in the water"
        if not self.armed and self.world.contact == Contact.AIR:
            return "vehicle not on the ground"
        if self.mode == FlightMode.OFFBOARD and not self._offboard_signal():
            return "offboard control signal lost: switch mode first"
        return None

    def prearm_ok(self) -> bool:
        """SYS_STATUS's pre-arm bit (MAVSDK's ``is_armable``): arming would be accepted."""
        return self.arm_refusal() is None

    def _offboard_signal(self) -> bool:
        return self.t_s - self.setpoint_t_s <= float(self.params.get("COM_OF_LOSS_T"))

    def landed(self) -> bool:
        """PX4's land detector: on a surface for ``land_detect_s``."""
        since = self._contact_since_s
        return since is not None and self.t_s - since >= self.land_detect_s

    def landed_state(self) -> LandedState:
        if not self.armed or (self.landed() and self._cmd[2] > -LIFTOFF_CLIMB_M_S):
            return LandedState.ON_GROUND
        if self.mode == FlightMode.AUTO_TAKEOFF:
            return LandedState.TAKEOFF
        descending = self.rtl.descending
        if self.mode == FlightMode.AUTO_LAND or (self.mode == FlightMode.AUTO_RTL and descending):
            return LandedState.LANDING
        return LandedState.IN_AIR

    def height_above_home_m(self) -> float:
        return float(self.home_ned_m[2] - self.world.vehicle.pos_m[2])

    def relative_altitude_m(self) -> float:
        """What PX4 reports as the relative altitude: the height above home plus its error in
        the first minutes (``sitl_stub.baro``)."""
        return self.height_above_home_m() + self.relative_alt_error.error_m(self.t_s)

    def take_events(self) -> list[Event]:
        out, self.events = self.events, []
        return out

    # -- commands ----------------------------------------------------------------------------
    def request_arm(self, force: bool = False) -> Verdict:
        """``force`` (p2 = 21196) skips the pre-arm checks, as PX4 does."""
        if self.armed:
            return ACCEPTED
        reason = self.arm_refusal()
        if reason is not None and not force:
            return self._refuse(f"Arming denied: {reason}")
        self.armed, self._took_off = True, False
        self._landed_t_s = self.t_s
        self.home_ned_m = self.world.vehicle.pos_m.copy()
        self.home_revision += 1
        self._enter(self.mode, "armed")
        self._emit("armed", "Armed", Severity.INFO)
        return ACCEPTED

    def request_disarm(self, force: bool = False, reason: str = "disarm command") -> Verdict:
        if not self.armed:
            return ACCEPTED
        if not force and not self.landed():
            return self._refuse("Disarming denied: not landed")
        self.armed = False
        self.revision += 1
        self._emit("disarmed", f"Disarmed ({reason})", Severity.INFO)
        intended = self._intended
        if intended is not None and self.mode != intended:
            self._enter(intended, "failsafe cleared: back to the user's mode")
        self._users_mode()
        return ACCEPTED

    def request_takeoff(self, alt_amsl_m: float = math.nan) -> Verdict:
        if not self.armed:
            return self._refuse("Takeoff denied: disarmed")
        if not self.position_ok():
            return self._refuse("Takeoff denied: no valid position")
        if self.mode == FlightMode.AUTO_TAKEOFF:
            # PX4 Commander accepts NAV_TAKEOFF while already taking off and keeps the climb
            # (docs/SIMULATION.md): MAVSDK resends a command whose ACK was lost.
            return ACCEPTED
        if not self.landed():
            return self._refuse("Takeoff denied: already flying")
        alt_above_home = float(self.params.get("MIS_TAKEOFF_ALT"))
        if math.isfinite(alt_amsl_m):  # PX4 NAV_TAKEOFF p7 is AMSL; MAVSDK sends NaN
            origin = self.world.params.origin_alt_m
            alt_above_home = alt_amsl_m - origin + float(self.home_ned_m[2])
        if not alt_above_home > 0.0 or alt_above_home <= self.height_above_home_m():
            return self._refuse(
                f"Takeoff denied: altitude {alt_above_home:.1f} m not above the vehicle"
            )
        pos = self.world.vehicle.pos_m
        self._users_mode()
        self._enter(FlightMode.AUTO_TAKEOFF, "takeoff command")
        self._target = np.array([pos[0], pos[1], self.home_ned_m[2] - alt_above_home])
        return ACCEPTED

    def request_land(self) -> Verdict:
        if not self.armed:
            return self._refuse("Land denied: disarmed")
        if not self.position_ok():
            return self._refuse("Land denied: no valid position")
        self._users_mode()
        self._enter(FlightMode.AUTO_LAND, "land command")
        return ACCEPTED

    def request_mode(self, mode: FlightMode, source: str = "command") -> Verdict:
        """DO_SET_MODE (``source="command"``) or the pilot's RC switch (``source="rc"``). An
        accepted request is the user's intention: no failsafe returns to the mode before it."""
        if self.armed and mode in NEEDS_POSITION and not self.position_ok():
            return self._refuse(f"Switching to {mode.name} denied: no valid position")
        if mode == self.mode:
            self._users_mode()
            return ACCEPTED
        if mode == FlightMode.OFFBOARD:
            if self.t_s - self.setpoint_t_s > OFFBOARD_ENTRY_FRESH_S:
                return self._refuse("Switching to Offboard denied: no setpoints")
            if not self.position_ok():
                return self._refuse("Switching to Offboard denied: no valid position")
        if mode in (FlightMode.AUTO_MISSION, FlightMode.AUTO_READY):
            return self._refuse(f"Switching to {mode.name} denied: no mission")
        if mode == FlightMode.AUTO_TAKEOFF:
            return self.request_takeoff()
        landing = (FlightMode.AUTO_LAND, FlightMode.AUTO_RTL, FlightMode.AUTO_PRECLAND)
        if mode in landing and not self.armed:
            return self._refuse(f"Switching to {mode.name} denied: disarmed")
        if source == "rc":
            self.rc_present = True
        self._users_mode()
        self._enter(mode, "pilot (RC)" if source == "rc" else "mode command")
        return ACCEPTED

    def request_reposition(self, north_m: float, east_m: float, down_m: float) -> Verdict:
        """DO_REPOSITION: Hold at a world NED point (NaN down keeps the current height)."""
        if not self.armed or self.landed():
            return self._refuse("Reposition denied: not flying")
        if not self.position_ok():
            return self._refuse("Reposition denied: no valid position")
        if not math.isfinite(down_m):
            down_m = float(self.world.vehicle.pos_m[2])
        self._users_mode()
        self._enter(FlightMode.AUTO_LOITER, "reposition command")
        self._target = np.array([north_m, east_m, down_m])
        return ACCEPTED

    def offboard_setpoint(self, sp: OffboardTarget) -> None:
        self.setpoint, self.setpoint_t_s = sp, self.t_s
        self.setpoints_received += 1
        if self.mode == FlightMode.OFFBOARD:
            self.setpoints_in_offboard += 1

    def on_landing_target(self, msg: Any) -> None:
        """LANDING_TARGET: PX4's receiver keeps only a LOCAL_NED position (``px4_fix``)."""
        fix = px4_fix(msg, self.t_s, self.ekf_origin_ned_m)
        if isinstance(fix, str):
            self._emit("refused", fix, Severity.CRITICAL)
        elif fix is not None:
            self.precland.on_fix(fix)

    def on_heartbeat(self, sysid: int, mav_type: int) -> None:
        """A HEARTBEAT from another system: a GCS or companion keeps the data link alive."""
        if mav_type in LINK_PEER_TYPES:
            self.gcs_heartbeat()

    def request_pilot_mode(self, name: str) -> Verdict:
        """The PILOT_MODE fault: the pilot's RC mode switch, by PX4 mode name."""
        return self.request_mode(FlightMode.from_name(name), source="rc")

    def gcs_heartbeat(self) -> None:
        self.gcs_heartbeat_t_s = self.t_s
        if self.failsafes.gcs_heard():
            self._emit("datalink", "Data link regained", Severity.INFO)

    def lose_position(self, duration_s: float) -> None:
        self.position_lost_until_s = max(self.position_lost_until_s, self.t_s + duration_s)
        self._emit("fault", f"Position estimate lost for {duration_s:.1f} s", Severity.CRITICAL)

    # -- stepping ----------------------------------------------------------------------------
    def step(self, dt_s: float) -> None:
        self._check_failsafes()
        cmd, yaw = self._command(dt_s)
        self._cmd = cmd
        was_landed = self.landed()
        self.world.step(dt_s, cmd, yaw, motors_on=self.armed)
        if self.world.contact == Contact.AIR:
            self._contact_since_s = None
        elif self._contact_since_s is None:
            self._contact_since_s = self.t_s
        self._after_step(was_landed)

    def _command(self, dt_s: float) -> tuple[FloatArray, float | None]:
        pos = self.world.vehicle.pos_m
        lim = guidance.limits_from(self.params)
        blind = not self.position_ok()
        if not self.armed:
            return np.zeros(3), None
        if self.mode == FlightMode.OFFBOARD and self.setpoint is not None:
            return guidance.offboard(
                pos, float(self.world.vehicle.yaw_rad), self.setpoint, lim, dt_s
            )
        if self.mode == FlightMode.AUTO_TAKEOFF:
            return guidance.climb_to(pos, self._target, self.params.get("MPC_TKO_SPEED"), lim), None
        if self.mode == FlightMode.AUTO_LAND:
            height = self.world.height_above_surface_m()
            profile = guidance.land_profile_from(self.params)
            return guidance.land(pos, self._target[:2], height, profile, lim, blind=blind), None
        if self.mode == FlightMode.AUTO_RTL:
            height = self.world.height_above_surface_m()
            cruise = self.cruise_override_m_s
            return self.rtl.command(pos, self.home_ned_m, height, cruise, blind), None
        if self.mode == FlightMode.AUTO_PRECLAND and not blind:
            height, origin_down = self.world.height_above_surface_m(), self.ekf_origin_ned_m[2]
            vel = self.precland.command(pos, height, self.t_s, float(origin_down))
            for text in self.precland.texts:
                self._emit("precland", text, Severity.INFO)
            self.precland.texts.clear()
            return vel, None
        if self.mode in PILOT_MODES and not self.rc_present:
            drift = self.world.wind_velocity()
            return np.array([drift[0], drift[1], BLIND_DESCENT_M_S]), None
        return guidance.hold(pos, self._target, lim, blind=blind), None

    # -- progress and failsafes ----------------------------------------------------------------
    def _after_step(self, was_landed: bool) -> None:
        if self.armed and not was_landed and self.landed():
            self._landed_t_s = self.t_s
            where = self.world.contact.value
            sev = Severity.CRITICAL if self.world.contact == Contact.WATER else Severity.INFO
            self._emit("landed", f"Landing detected ({where})", sev)
        elif self.armed and was_landed and not self.landed():
            self._took_off, self._landed_t_s = True, None
            self._emit("takeoff", "Takeoff detected", Severity.INFO)
        self._advance_mode()
        self._auto_disarm()

    def _advance_mode(self) -> None:
        alt_rad = self.params.get("NAV_MC_ALT_RAD")
        pos = self.world.vehicle.pos_m
        if self.mode == FlightMode.AUTO_TAKEOFF and pos[2] - self._target[2] < alt_rad:
            target = self._target.copy()
            self._enter(FlightMode.AUTO_LOITER, "takeoff complete")
            self._target = target  # PX4 loiters at the takeoff altitude, not where it switched
        if self.mode == FlightMode.AUTO_RTL:
            text = self.rtl.advance(pos, self.home_ned_m)
            if text is not None:
                self._emit("rtl", text, Severity.INFO)

    def _auto_disarm(self) -> None:
        if not self.armed or not self.landed() or self._landed_t_s is None:
            return
        if self._cmd[2] < -LIFTOFF_CLIMB_M_S and self.world.contact != Contact.WATER:
            self._landed_t_s = self.t_s  # commanded to climb: not "landed" for the detector
            return
        delay = self.params.get("COM_DISARM_LAND" if self._took_off else "COM_DISARM_PRFLT")
        if delay >= 0 and self.t_s - self._landed_t_s >= delay:
            self.request_disarm(
                reason="auto disarm after landing" if self._took_off else "auto disarm: no takeoff"
            )

    def _check_failsafes(self) -> None:
        inputs = FailsafeInputs(
            self.t_s,
            self.armed,
            self.landed(),
            self.mode,
            self.setpoint_t_s,
            self.position_ok(),
            self.gcs_heartbeat_t_s,
            float(self.world.vehicle.battery_frac),
        )
        self._end_fallback()
        for trigger in self.failsafes.check(inputs):
            self._failsafe(trigger)

    def _end_fallback(self) -> None:
        """A mode fallback whose condition has cleared gives the vehicle back to the user's mode
        (PX4 re-evaluates it every cycle; no STATUSTEXT, the mode shows in the next HEARTBEAT). A
        position fallback over OFFBOARD while setpoints are still missing becomes the offboard
        loss's own mode instead, also without a new announcement (PX4 announces escalations)."""
        intended = self._intended
        if not (self.armed and self._fallback and intended is not None) or not self.position_ok():
            return
        if intended == FlightMode.OFFBOARD and not self._offboard_signal():
            action = OFFBOARD_LOSS_ACTIONS[int(self.params.get("COM_OBL_RC_ACT"))]
            mode = ACTION_MODES.get(action)
            if mode is not None and mode != self.mode:
                self._enter(mode, "failsafe: offboard control lost")
            return
        self._users_mode()
        self._enter(intended, "failsafe cleared: back to the user's mode")

    def _failsafe(self, trigger: Trigger) -> None:
        action, why = trigger.action, trigger.why
        if action == FailsafeAction.NONE:
            self._emit("warning", why, Severity.WARNING)
        elif action in (FailsafeAction.TERMINATE, FailsafeAction.DISARM):
            self._emit("failsafe", f"{FAILSAFE_TEXT}: {why}, {action.value}", Severity.CRITICAL)
            self.request_disarm(force=True, reason=f"failsafe {action.value}")
        else:
            mode = ACTION_MODES[action]
            text = f"{FAILSAFE_TEXT}: {why}, switching to {mode.name}"
            first = self._intended is None
            intended = self.mode if first else self._intended
            fallback = trigger.clears and (first or self._fallback)  # a latched one stays latched
            self._emit("failsafe", text, Severity.CRITICAL, mode)
            self._enter(mode, f"failsafe: {why}")
            self._intended = intended if intended in RESUMABLE_MODES else None
            self._fallback = fallback and self._intended is not None

    # -- helpers -----------------------------------------------------------------------------
    def _users_mode(self) -> None:
        """A mode the user chose (a command, the pilot's switch): no failsafe returns from it."""
        self._intended, self._fallback = None, False

    def _enter(self, mode: FlightMode, why: str) -> None:
        """Switch mode and set its targets from where the vehicle is now."""
        pos = self.world.vehicle.pos_m.copy()
        changed = mode != self.mode
        self.mode = mode
        self._target = pos
        if mode == FlightMode.AUTO_RTL:
            self.rtl.enter(pos, self.home_ned_m, landed=self.landed())
        if mode == FlightMode.AUTO_PRECLAND:
            self.precland.enter(pos, self.t_s)
        self.revision += 1
        if changed:
            self._emit("mode", f"Mode {mode.name} ({why})", Severity.INFO, mode)

    def _refuse(self, text: str) -> Verdict:
        self._emit("refused", text, Severity.CRITICAL)
        return Verdict(False, text)

    def _emit(
        self, kind: str, text: str, severity: Severity, mode: FlightMode | None = None
    ) -> None:
        self.events.append(Event(self.t_s, kind, text, severity, (mode or self.mode).name))
