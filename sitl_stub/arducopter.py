"""ArduCopter-like flight modes and failsafes on the shared World (the stub's ArduPilot flavour).

Pure logic like ``sitl_stub.autopilot`` (PX4's): no I/O, the world's sim time its only clock.
The behaviours and the facts they come from (docs/FACTS.md)::

    boot ─► STABILIZE, disarmed; arming refused in RTL, LAND, BRAKE, AUTO, ... (§7 "Arm: BRAKE
            mode not armable", MAV_RESULT_FAILED), allowed in GUIDED, LOITER, STABILIZE, ...
    GUIDED ─NAV_TAKEOFF (p7 m above home, §2)─► climb, then hover in GUIDED
    GUIDED, velocity setpoint older than GUID_TIMEOUT ─► stop and hover in GUIDED for ever (§7)
    LAND / RTL ─land complete─► disarmed, and the mode stays LAND / RTL (§7)
    any, flying ─no heartbeat from MAV_GCS_SYSID for FS_GCS_TIMEOUT (FS_GCS_ENABLE ≠ 0)─►
            RTL (or LAND, FS_GCS_ENABLE 4/5); skipped while that id was never heard; on the
            ground only "GCS Failsafe" is announced (§7)
    GUIDED/LOITER/RTL/..., flying ─position estimate lost─► LAND, blind (the EKF failsafe)
    armed, land complete ─DISARM_DELAY─► disarmed

The land detector reports "landed" ``LAND_DETECT_S`` after ground contact (§7: landed state
follows contact by ≈ 1.8 s); disarming by command is refused before that.
``set_velocity_ned`` setpoints carry an absolute yaw that the copter turns to (§7); body-frame
velocity is rotated by the heading only, yaw rate honoured (§7). Local NED is relative to the
EKF origin (the first position fix), home is where the copter armed (§7).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sitl_stub import guidance
from sitl_stub.autopilot import ACCEPTED, Event, Severity, Verdict
from sitl_stub.copter_failsafes import GcsFailsafe, GcsLink
from sitl_stub.copter_modes import FLOWN, GUIDED_FLAG_MODES, NEEDS_POSITION, NOT_ARMABLE, CopterMode
from sitl_stub.copter_precland import CopterPrecLand
from sitl_stub.copter_rtl import ALT_ACCEPT_M, CopterRtl, copter_limits, land_profile
from sitl_stub.guidance import OffboardTarget
from sitl_stub.modes import LandedState
from sitl_stub.params import ParamTable
from sitl_stub.precland import copter_fix
from sitl_stub.world import LIFTOFF_CLIMB_M_S, Contact, World

FloatArray = NDArray[np.float64]

MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MODE_FLAG_AUTO, MODE_FLAG_GUIDED, MODE_FLAG_STABILIZE = 4, 8, 16
LAND_DETECT_S = 1.8
"""Ground contact → "landed" (docs/FACTS.md §7, measured on ArduCopter SITL)."""
MIN_ARM_BATTERY_FRAC = 0.10


class ArduCopter:
    """One copter's flight controller: mode, arming, failsafes, home, stepping the world.

    The same surface as ``sitl_stub.autopilot.Autopilot`` where the MAVLink side needs it
    (``sitl_stub.flightcontroller.FlightController``)."""

    mav_autopilot = MAV_AUTOPILOT_ARDUPILOTMEGA

    def __init__(self, world: World, params: ParamTable, warmup_s: float = 1.0) -> None:
        self.world, self.params, self.warmup_s = world, params, warmup_s
        self.armed = False
        self.mode = CopterMode.STABILIZE
        self.revision = 0
        self.home_revision = 0
        self.ekf_origin_ned_m = world.vehicle.pos_m.copy()
        self.home_ned_m = world.vehicle.pos_m.copy()
        self.events: list[Event] = []
        self.setpoint: OffboardTarget | None = None
        """The GUIDED target (setpoints outside GUIDED are ignored, as ArduCopter does)."""
        self.setpoint_t_s = -math.inf
        """When the newest setpoint arrived, in any mode (the outcome record's ``last_t_s``)."""
        self._guided_t_s = -math.inf
        """When the GUIDED target was last set: GUID_TIMEOUT counts from here."""
        self.setpoints_received = 0
        self.setpoints_in_offboard = 0
        """...of which arrived in GUIDED, i.e. were followed."""
        self.gcs = GcsFailsafe(params)
        self.position_lost_until_s = 0.0
        self.cruise_override_m_s: float | None = None
        self.rtl = CopterRtl(params)
        self.precland = CopterPrecLand(params)
        self._target = world.vehicle.pos_m.copy()
        self._taking_off = False
        self._contact_since_s: float | None = -math.inf
        self._ground_since_s: float | None = None
        self._cmd = np.zeros(3)
        self._said: set[str] = set()

    # -- queries --------------------------------------------------------------------------
    @property
    def t_s(self) -> float:
        return self.world.t_s

    @property
    def gcs_heartbeat_t_s(self) -> float | None:
        """Last heartbeat from MAV_GCS_SYSID; None: never heard (the failsafe is skipped)."""
        return self.gcs.last_heartbeat_t_s

    @property
    def gcs_failsafe(self) -> bool:
        return self.gcs.state == GcsLink.LOST

    @property
    def mode_name(self) -> str:
        return self.mode.name

    def custom_mode(self) -> int:
        return int(self.mode)

    def mode_flags(self) -> int:
        flags = MODE_FLAG_STABILIZE
        if self.mode in GUIDED_FLAG_MODES:
            flags |= MODE_FLAG_GUIDED
        if self.mode == CopterMode.AUTO:
            flags |= MODE_FLAG_AUTO
        return flags

    def position_ok(self) -> bool:
        return self.t_s >= self.warmup_s and self.t_s >= self.position_lost_until_s

    def landed(self) -> bool:
        return self.world.contact != Contact.AIR

    def land_complete(self) -> bool:
        """ArduCopter's land detector: on a surface for LAND_DETECT_S."""
        since = self._contact_since_s
        return since is not None and self.t_s - since >= LAND_DETECT_S

    def arm_refusal(self) -> str | None:
        """Why arming would be refused now (None: it would be accepted)."""
        if self.mode in NOT_ARMABLE and self.t_s >= self.warmup_s:
            return f"Arm: {self.mode.name} mode not armable"
        return self.prearm_refusal()

    def prearm_ok(self) -> bool:
        """SYS_STATUS's pre-arm bit (MAVSDK's ``is_armable``): the PreArm checks only. The
        mode check is an "Arm:" check made when arming, so a copter in BRAKE reports armable
        and then refuses (issue 12: ``check`` passed a vehicle in BRAKE that could not arm)."""
        return self.prearm_refusal() is None

    def prearm_refusal(self) -> str | None:
        if self.t_s < self.warmup_s:
            return "PreArm: waiting for a position estimate (EKF)"
        if self.mode in NEEDS_POSITION and not self.position_ok():
            return "PreArm: Need Position Estimate"
        if float(self.world.vehicle.battery_frac) < MIN_ARM_BATTERY_FRAC:
            return "PreArm: Battery below minimum"
        if self.world.contact == Contact.WATER:
            return "PreArm: vehicle in the water"
        if not self.armed and not self.landed():
            return "Arm: vehicle not on the ground"
        return None

    def landed_state(self) -> LandedState:
        if not self.armed or (self.land_complete() and self._cmd[2] > -LIFTOFF_CLIMB_M_S):
            return LandedState.ON_GROUND
        if self._taking_off:
            return LandedState.TAKEOFF
        if self.mode == CopterMode.LAND or (self.mode == CopterMode.RTL and self.rtl.descending):
            return LandedState.LANDING
        return LandedState.IN_AIR

    def height_above_home_m(self) -> float:
        return float(self.home_ned_m[2] - self.world.vehicle.pos_m[2])

    def relative_altitude_m(self) -> float:
        """Height above home; ArduCopter's baro error is not modelled (not measured)."""
        return self.height_above_home_m()

    def take_events(self) -> list[Event]:
        out, self.events = self.events, []
        return out

    # -- commands ----------------------------------------------------------------------------
    def request_arm(self, force: bool = False) -> Verdict:
        if self.armed:
            return ACCEPTED
        reason = self.arm_refusal()
        if reason is not None and not force:
            return self._refuse(reason)
        self.armed, self._taking_off = True, False
        self._ground_since_s = self.t_s
        self.home_ned_m = self.world.vehicle.pos_m.copy()
        self.home_revision += 1
        self._enter(self.mode, "armed")
        self._emit("armed", "Arming motors", Severity.INFO)
        return ACCEPTED

    def request_disarm(self, force: bool = False, reason: str = "disarm command") -> Verdict:
        if not self.armed:
            return ACCEPTED
        if not force and not self.land_complete():
            return self._refuse("Disarm: not landed")
        self.armed, self._taking_off = False, False
        self.revision += 1
        self._emit("disarmed", f"Disarming motors ({reason})", Severity.INFO)
        return ACCEPTED

    def request_takeoff(self, alt_above_home_m: float) -> Verdict:
        """NAV_TAKEOFF: p7 is the height above home in m (MAVSDK sends it, docs/FACTS.md §2)."""
        if not self.armed:
            return self._refuse("Takeoff: motors not armed")
        if self.mode != CopterMode.GUIDED:
            return self._refuse(f"Takeoff: not in GUIDED ({self.mode.name})")
        if not self.position_ok():
            return self._refuse("Takeoff: no position estimate")
        if not self.landed():
            return self._refuse("Takeoff: already flying")
        if not math.isfinite(alt_above_home_m) or alt_above_home_m <= self.height_above_home_m():
            return self._refuse(f"Takeoff: altitude {alt_above_home_m:.1f} m not above the copter")
        pos = self.world.vehicle.pos_m
        self._target = np.array([pos[0], pos[1], self.home_ned_m[2] - alt_above_home_m])
        self._taking_off, self.setpoint = True, None
        self._emit("takeoff", f"Takeoff to {alt_above_home_m:.1f} m", Severity.INFO)
        return ACCEPTED

    def request_land(self) -> Verdict:
        return self.request_mode(CopterMode.LAND)

    def request_mode(self, mode: CopterMode, source: str = "command") -> Verdict:
        """DO_SET_MODE / SET_MODE (``source="command"``) or the pilot's switch (``"rc"``)."""
        if mode == self.mode:
            return ACCEPTED
        if mode not in FLOWN:
            return self._refuse(f"Mode change to {mode.name} failed: not supported by the stub")
        if mode in NEEDS_POSITION and not self.position_ok():
            return self._refuse(f"Mode change to {mode.name} failed: requires position")
        self._enter(mode, "pilot (RC)" if source == "rc" else "mode command")
        return ACCEPTED

    def request_pilot_mode(self, name: str) -> Verdict:
        """The PILOT_MODE fault: the pilot's mode switch, by ArduCopter (or PX4) name."""
        return self.request_mode(CopterMode.from_name(name), source="rc")

    def request_reposition(self, north_m: float, east_m: float, down_m: float) -> Verdict:
        """DO_REPOSITION: fly to a world NED point in GUIDED (NaN down keeps the height)."""
        if not self.armed or self.land_complete():
            return self._refuse("Reposition: not flying")
        if not math.isfinite(down_m):
            down_m = float(self.world.vehicle.pos_m[2])
        if self.mode != CopterMode.GUIDED:
            self._enter(CopterMode.GUIDED, "reposition command")
        self.setpoint = OffboardTarget((north_m, east_m, down_m), None, None, None, False)
        self._guided_t_s, self._taking_off = self.t_s, False
        return ACCEPTED

    def offboard_setpoint(self, sp: OffboardTarget) -> None:
        self.setpoints_received += 1
        self.setpoint_t_s = self.t_s
        if self.mode != CopterMode.GUIDED:
            return
        self.setpoints_in_offboard += 1
        self.setpoint, self._guided_t_s = sp, self.t_s
        self._taking_off = False  # a new GUIDED target replaces the take-off climb

    def on_landing_target(self, msg: Any) -> None:
        """LANDING_TARGET: read only with PLND_ENABLED and PLND_TYPE 1 (``copter_fix``)."""
        if not self.precland.accepts_fixes():
            return
        v = self.world.vehicle
        rangefinder = self.world.height_above_surface_m()
        fix = copter_fix(msg, self.t_s, v.pos_m, float(v.yaw_rad), rangefinder)
        if isinstance(fix, str):
            if "frame" not in self._said:
                self._said.add("frame")
                self._emit("precland", fix, Severity.INFO)
        elif fix is not None:
            self.precland.on_fix(fix, v.pos_m)

    def on_heartbeat(self, sysid: int, mav_type: int) -> None:
        """Only MAV_GCS_SYSID's heartbeats feed the GCS failsafe (docs/FACTS.md §7)."""
        if self.gcs.heard(sysid, self.t_s):
            self._emit("datalink", "GCS Failsafe Cleared", Severity.INFO)

    def lose_position(self, duration_s: float) -> None:
        self.position_lost_until_s = max(self.position_lost_until_s, self.t_s + duration_s)
        self._emit("fault", f"Position estimate lost for {duration_s:.1f} s", Severity.CRITICAL)

    # -- stepping ----------------------------------------------------------------------------
    def step(self, dt_s: float) -> None:
        self._check_failsafes()
        cmd, yaw = self._command(dt_s)
        self._cmd = cmd
        was_air = self.world.contact == Contact.AIR
        self.world.step(dt_s, cmd, yaw, motors_on=self.armed)
        self._after_step(was_air)

    def _command(self, dt_s: float) -> tuple[FloatArray, float | None]:
        pos, p = self.world.vehicle.pos_m, self.params
        lim, blind = copter_limits(p), not self.position_ok()
        if not self.armed or (self.land_complete() and not self._taking_off):
            return np.zeros(3), None  # on the ground only a GUIDED take-off lifts off
        if self.mode == CopterMode.GUIDED:
            return self._guided(pos, lim, dt_s)
        if self.mode == CopterMode.LAND and self.precland.enabled and not blind:
            vel = self.precland.command(pos, self.world.height_above_surface_m(), self.t_s)
            for text in self.precland.texts:
                self._emit("precland", text, Severity.INFO)
            self.precland.texts.clear()
            return vel, None
        if self.mode == CopterMode.LAND:
            height = self.world.height_above_surface_m()
            vel = guidance.land(pos, self._target[:2], height, land_profile(p), lim, blind=blind)
            return vel, None
        if self.mode == CopterMode.RTL:
            height = self.world.height_above_surface_m()
            cruise = self.cruise_override_m_s
            return self.rtl.command(pos, self.home_ned_m, height, cruise, blind), None
        if self.mode in (CopterMode.ALT_HOLD, CopterMode.STABILIZE):
            drift = self.world.wind_velocity()  # centred sticks: level, no position hold
            down = guidance.Z_P_PER_S * float(self._target[2] - pos[2])
            return guidance.saturate(np.array([drift[0], drift[1], down]), lim), None
        return guidance.hold(pos, self._target, lim, blind=blind), None

    def _guided(
        self, pos: FloatArray, lim: guidance.Limits, dt_s: float
    ) -> tuple[FloatArray, float | None]:
        if self._taking_off:
            climb = self.params.get("WPNAV_SPEED_UP") / 100.0
            return guidance.climb_to(pos, self._target, climb, lim), None
        sp = self.setpoint
        if sp is not None and sp.pos_ned_m is None and self._velocity_timed_out():
            # GUID_TIMEOUT: the copter stops where its velocity lag takes it and hovers (§7).
            tau = self.world.params.vehicle.tau_s
            self._target = pos + self.world.vehicle.vel_m_s * tau
            self._target[2] = pos[2]
            self.setpoint = sp = None
        if sp is None:
            return guidance.hold(pos, self._target, lim, blind=not self.position_ok()), None
        return guidance.offboard(pos, float(self.world.vehicle.yaw_rad), sp, lim, dt_s)

    def _velocity_timed_out(self) -> bool:
        return self.t_s - self._guided_t_s > self.params.get("GUID_TIMEOUT")

    # -- progress and failsafes ----------------------------------------------------------------
    def _after_step(self, was_air: bool) -> None:
        if was_air and self.landed():
            self._contact_since_s = self.t_s
            if self.world.contact == Contact.WATER:
                self._emit("landed", "Crash: in the water", Severity.CRITICAL)
        elif not was_air and not self.landed():
            self._contact_since_s = None
            if self.armed:
                self._emit("takeoff", "Takeoff detected", Severity.INFO)
        if self._taking_off and self.world.vehicle.pos_m[2] - self._target[2] < ALT_ACCEPT_M:
            self._taking_off = False  # reached: hover at the take-off height in GUIDED
        if self.mode == CopterMode.RTL:
            text = self.rtl.advance(self.world.vehicle.pos_m, self.home_ned_m, self.t_s)
            if text is not None:
                self._emit("rtl", text, Severity.INFO)
        self._auto_disarm()

    def _auto_disarm(self) -> None:
        if not self.armed:
            return
        if not self.land_complete() or self._taking_off or self._cmd[2] < -LIFTOFF_CLIMB_M_S:
            self._ground_since_s = None
            return
        if self._ground_since_s is None:
            self._ground_since_s = self.t_s
            self._emit("landed", f"Land complete ({self.world.contact.value})", Severity.INFO)
        if self.mode in (CopterMode.LAND, CopterMode.RTL):
            self.request_disarm(force=True, reason=f"landed in {self.mode.name}")
            return
        delay = self.params.get("DISARM_DELAY")
        if delay > 0 and self.t_s - self._ground_since_s >= delay:
            self.request_disarm(force=True, reason="auto disarm after DISARM_DELAY")

    def _check_failsafes(self) -> None:
        flying = self.armed and not self.land_complete()
        if not self.position_ok() and flying and self.mode in NEEDS_POSITION:
            # ekf_check.cpp: "EKF variance", then the mode, then what it changed to
            self._emit("fault", "EKF variance", Severity.CRITICAL)
            self._enter(CopterMode.LAND, "EKF failsafe")
            self._emit("failsafe", "EKF Failsafe: changed to LAND Mode", Severity.CRITICAL)
        self._check_gcs(flying)

    def _check_gcs(self, flying: bool) -> None:
        if not self.gcs.trips(self.t_s):
            return
        action = self.gcs.action(self.armed, flying, self.mode)
        # events.cpp announce_failsafe: WARNING, before the action; the action is named only
        # where the mode does not change
        said = ""
        if action == "disarm":
            said = " - Disarming"
        elif action is None and self.armed:
            said = " - Continuing Landing"
        self._emit("failsafe", f"GCS Failsafe{said}", Severity.WARNING)
        if action == "disarm":
            self.request_disarm(force=True, reason="GCS failsafe on the ground")
        elif isinstance(action, CopterMode):
            self._enter(action, "GCS failsafe")

    # -- helpers -----------------------------------------------------------------------------
    def _enter(self, mode: CopterMode, why: str) -> None:
        """Switch mode and set its targets from where the copter is now."""
        pos = self.world.vehicle.pos_m.copy()
        changed = mode != self.mode
        self.mode, self._target = mode, pos
        if changed:
            self.setpoint, self._taking_off = None, False
        if mode == CopterMode.RTL:
            self.rtl.enter(pos, self.home_ned_m)
        if mode == CopterMode.LAND and changed:
            self.precland.enter(pos)
        self.revision += 1
        if changed:
            self._emit("mode", f"Mode {mode.name} ({why})", Severity.INFO)

    def _refuse(self, text: str) -> Verdict:
        self._emit("refused", text, Severity.CRITICAL)
        return Verdict(False, text)

    def _emit(self, kind: str, text: str, severity: Severity) -> None:
        self.events.append(Event(self.t_s, kind, text, severity, self.mode.name))
