"""The supervisor: every rule on every tick, in one priority order; the last stage before the
vehicle. Pure apart from its state machines' state; time comes from the injected clock.

Each tick every machine is updated first (so timers stay true even while a higher rule rules),
then the first rule with an opinion decides::

     1 pilot       RELEASE                  a mode we did not ask for (latched)
     - conflict    HOLD                     telemetry two vehicles with one id would send
     2 touchdown   DISARM / RELEASE / HOLD  on the deck; disarmed by someone else; landed elsewhere
     - timeout     RETURN                   the flight timer ran out (never over RELEASE/DISARM)
     3 link        HOLD / STOP / RETURN     lost / telemetry stale / back after a loss;
                   HOLD|RETURN|LAND         the autopilot's own failsafe: in a link fault, or
                                            announced (pilot.py)
     4 nan_guard   STOP / HOLD → RETURN     NaN/inf in the proposal this tick / repeatedly
     5 estimator   HOLD|RETURN / STOP       unhealthy for the grace period / within it
     6 battery     RETURN / LAND            low or critical; critical over the deck lands
     7 geofence    RETURN|HOLD              the measured motion would stop outside the fence
     8 camera      CLIMB_SEARCH / HOLD→RETURN   blind / dead
     9 target      STOP / CLIMB_SEARCH / HOLD→RETURN   lost / re-acquiring / attempts exhausted
    10 setpoint    STOP                     nothing proposed (and no rule above flies its own;
                                            in the final descent the supervisor carries on down)
    11 nominal     CONTINUE                 the proposal, within the speed limits, the descent
                                            gate (cone, fresh detection) and the fence clamp

After the walk:

- Handover latch: once a decision hands the vehicle to the autopilot (HOLD, RETURN, LAND), no
  later decision commands offboard again; they can only escalate HOLD → RETURN → LAND. RELEASE
  and DISARM pass the latch. One supervisor per flight.
- Faults: an exception inside a tick is reported with ``on_fault`` and answered like a shutdown
  (the safe state for where the vehicle is), latched.
- Over the deck (target FINAL), HOLD and RETURN become LAND: hovering (or leaving) 0.6 m above a
  moving deck puts the vehicle over the water; the autopilot's land puts it on the deck.

Phases: GROUND judges only arming/touchdown; TAKEOFF adds link, estimator, battery and geofence
(handovers only: there is no offboard stream to stop); ACQUIRE/DESCEND/TOUCHDOWN apply everything.
After a handover the vehicle counts as airborne whatever phase is reported.
"""

from __future__ import annotations

import math
from collections.abc import Collection
from dataclasses import dataclass, replace
from typing import Any

from flightapp.safety.config import SafetyConfig
from flightapp.safety.geofence import FenceState, Geofence
from flightapp.safety.guard import GuardState, SetpointGuard, SetpointWatchdog, WatchdogState
from flightapp.safety.inputs import TickInputs, clean_inputs
from flightapp.safety.pilot import FAILSAFE_GAP_S, PilotOverride, PilotState
from flightapp.safety.target import Steadiness, TargetState, TargetTracker
from flightapp.safety.touchdown import TouchdownMonitor, TouchdownState
from flightapp.safety.types import (
    HANDOVER_MODES,
    MODE_ACTIONS,
    Clock,
    Phase,
    Rule,
    SafetyAction,
    SafetyDecision,
    VehicleSnapshot,
    VelocitySetpoint,
    Verdict,
    normalize_modes,
)
from flightapp.safety.watchdogs import (
    BatteryLevel,
    BatteryMonitor,
    CameraState,
    CameraWatchdog,
    EstimatorMonitor,
    EstimatorState,
    LinkState,
    LinkWatchdog,
    link_state,
)
from flightapp.vision.detection import Detection

CLIMB_GAIN_PER_S = 1.0
"""Climb speed per metre still to go: the climb slows over the last metre instead of overshooting
the search altitude."""

A = SafetyAction


@dataclass(frozen=True)
class SupervisorStatus:
    """Every machine's state, for the per-tick flight log."""

    target: TargetState
    attempt: int
    link: LinkState
    camera: CameraState
    estimator: EstimatorState
    battery: BatteryLevel
    fence: FenceState
    guard: GuardState
    watchdog: WatchdogState
    pilot: PilotState
    touchdown: TouchdownState
    nan_total: int
    watchdog_trips: int
    latched: SafetyAction | None

    def as_dict(self) -> dict[str, Any]:
        return {k: (v.value if hasattr(v, "value") else v) for k, v in self.__dict__.items()}


class Supervisor:
    def __init__(self, config: SafetyConfig, clock: Clock, autopilot: str = "px4") -> None:
        """``autopilot``: ``px4`` or ``ardupilot`` (``vehicle.autopilot``); only PX4 ends its
        position fallback in a silent Hold (docs/FACTS.md §7), which the rules for it assume."""
        self.config = config
        self._clock = clock
        self._silent_position_fallback = autopilot == "px4"
        self._pilot = PilotOverride(config)
        self._touchdown = TouchdownMonitor(config)
        self._link = LinkWatchdog(config)
        self._guard = SetpointGuard(config)
        self._estimator = EstimatorMonitor(config)
        self._battery = BatteryMonitor(config)
        self._fence = Geofence(config)
        self._camera = CameraWatchdog(config)
        self._target = TargetTracker(config)
        self._steadiness = Steadiness(config.final_steady_window_s, config.final_steady_max_m_s)
        self._watchdog = SetpointWatchdog(config)
        self._latched: SafetyDecision | None = None
        self._last_snapshot: VehicleSnapshot | None = None
        self._yaw_deg: float | None = None
        self._handover_modes: frozenset[str] = frozenset()
        self._last_final: VelocitySetpoint | None = None
        """The last proposal flown in the final descent: what a blind final descent keeps."""
        self._deadline = math.inf
        self._timeout_s = math.inf
        self._link_fault_t = -math.inf
        """The last tick of a link fault the autopilot's failsafe may have seen (pilot.py)."""
        self._failsafe: SafetyAction | None = None
        """The strongest handover the autopilot's own failsafe has made (pilot.py)."""
        self._failsafe_said_t = -math.inf
        """The autopilot's last announcement of a failsafe (``VehicleSnapshot``)."""
        self._failsafe_blind = False
        """The autopilot's failsafe is (or turned out to be) the blind descent PX4 flies without a
        position estimate: taken up as HOLD, or as LAND before the 1 Hz health report said so."""
        self._position_was_ok = True
        self._position_lost_t = math.inf
        """When the vehicle's position estimate was last seen lost (``_position_back_t``)."""
        self._shown_mode = ""
        """The flight mode the vehicle showed on the last tick (upper case)."""
        self._position_back_t = -math.inf
        """When the vehicle's position estimate last came back after a loss (``PilotOverride``)."""
        self._failsafe_announced = False
        """``_failsafe`` came from an announcement, not a link fault."""
        self._failsafe_hold_t = -math.inf
        """An announced failsafe's HOLD: when the give-up clock starts."""
        self._shown_hold_t = -math.inf
        """The same for the failsafe mode the vehicle shows now (this episode's)."""
        self._handover_shown: SafetyAction | None = None
        """Our latched handover, once the vehicle has shown its mode: it was delivered."""
        self._failsafe_issued: Verdict | None = None
        """This tick's verdict of ``_failsafe_verdict`` (to know a latch came from it)."""
        self._latched_by_failsafe = False
        """``_latched`` is the autopilot's failsafe taken up, not a rule of ours."""
        self._failsafe_set_t = -math.inf
        """When ``_failsafe`` was last set."""
        self._landed_t = -math.inf
        """The last tick the vehicle reported landed."""

    def start_flight_timer(self, timeout_s: float) -> None:
        """The whole flight must end within ``timeout_s`` from now; then RETURN (a rule like
        the others: it never overrides the pilot's RELEASE or the touchdown's DISARM)."""
        self._timeout_s = timeout_s
        self._deadline = self._clock() + timeout_s

    @property
    def over_deck(self) -> bool:
        """The final descent (FINAL) after the last tick."""
        return self._target.over_deck

    @property
    def attempt(self) -> int:
        """The current landing attempt (1-based; 0 before the first descent)."""
        return self._target.attempt

    def decide(
        self,
        snapshot: VehicleSnapshot,
        proposed: VelocitySetpoint | None,
        detection_age_s: float | None,
        frame_age_s: float | None,
        expected_mode: str | Collection[str],
        phase: Phase | str,
        detection: Detection | None = None,
    ) -> SafetyDecision:
        """This tick's decision. ``detection_age_s``: age of the newest frame in which the boat
        was found; ``frame_age_s``: age of the newest frame at all (None: none yet);
        ``expected_mode``: the mode(s) the mission has asked for; ``detection``: the newest
        detection, for the descent cone (without it the cone is not enforced).
        Raises ValueError only for a phase name that does not exist (a programming error)."""
        now = self._clock()
        phase = Phase(phase)
        max_age = self.config.max_frame_age_s
        inp = clean_inputs(
            now, snapshot, proposed, detection_age_s, frame_age_s, detection, max_age
        )
        self._last_snapshot = snapshot
        fence_verdict = self._update(inp, snapshot, phase, normalize_modes(expected_mode))
        decision = self._arbitrate(inp, phase, self._verdicts(inp, phase, fence_verdict))
        self._watchdog.feed(now, decision.setpoint)
        if decision.setpoint is not None:
            self._yaw_deg = decision.setpoint.yaw_deg
        return decision

    def setpoint_watchdog(self) -> SafetyDecision | None:
        """Poll from a timer independent of the control loop (≥ 20 Hz). A STOP to send at once if
        the loop has not decided for ``setpoint_timeout_s`` while streaming, else None."""
        found = self._watchdog.check(self._clock())
        if found is None:
            return None
        verdict, zero = found
        return SafetyDecision(A.STOP, zero, verdict.reason, Rule.WATCHDOG)

    def on_fault(self, what: str) -> SafetyDecision:
        """An exception in a control tick: the same safe state as a shutdown, named as a fault."""
        return self.on_shutdown(Rule.FAULT, f"fault in the control loop ({what})")

    def on_shutdown(self, rule: Rule = Rule.SHUTDOWN, why: str = "shutdown") -> SafetyDecision:
        """The safe state for Ctrl-C / SIGTERM: over the deck LAND, in the air ``shutdown_action``
        (never weaker than a handover already made), on the ground DISARM; latched."""
        terminal = self._terminal_verdict()
        if terminal is not None:
            return _decision(terminal, None)
        snap = self._last_snapshot
        if snap is not None and (not snap.armed or snap.landed):
            where = "not armed" if not snap.armed else "armed on the ground"
            return SafetyDecision(A.DISARM, None, f"{why}: {where}: disarm", rule)
        if self._target.over_deck:
            verdict = Verdict(rule, A.LAND, f"{why} over the deck: landing")
        elif snap is None:
            verdict = Verdict(rule, A.HOLD, f"{why} before any telemetry: holding")
        else:
            action = self.config.shutdown_action
            verdict = Verdict(rule, action, f"{why} in the air: {action.name}")
        return self._hand_over(verdict)

    def link_lost(self, snapshot: VehicleSnapshot) -> bool:
        """The link-loss rule on a snapshot, outside a tick (the handover's fallback asks)."""
        ages = [snapshot.telemetry_age_s, snapshot.heartbeat_age_s]
        tel, hb = (a if math.isfinite(a) else math.inf for a in ages)
        return link_state(self.config, snapshot.link_ok, tel, hb)[0] == LinkState.LOST

    @property
    def descent_allowed(self) -> bool:
        """The descent gate after the last tick: the boat centred and seen (or the final
        descent). Read by a mission whose autopilot flies the descent itself."""
        return self._target.descent_allowed

    def status(self) -> SupervisorStatus:
        return SupervisorStatus(
            target=self._target.state,
            attempt=self._target.attempt,
            link=self._link.state,
            camera=self._camera.state,
            estimator=self._estimator.state,
            battery=self._battery.level,
            fence=self._fence.state,
            guard=self._guard.state,
            watchdog=self._watchdog.state,
            pilot=self._pilot.state,
            touchdown=self._touchdown.state,
            nan_total=self._guard.total_bad,
            watchdog_trips=self._watchdog.trips,
            latched=None if self._latched is None else self._latched.action,
        )

    # ── one tick ──────────────────────────────────────────────────────────────────────────

    def _airborne(self, phase: Phase) -> bool:
        """Past the ground phase; a vehicle we have handed over is flying whatever the mission
        now reports (it may call its own state "aborted" → GROUND)."""
        return phase != Phase.GROUND or self._latched is not None

    def _commanding(self, phase: Phase) -> bool:
        return phase.offboard and self._latched is None

    def _update(
        self, inp: TickInputs, snap: VehicleSnapshot, phase: Phase, expected: frozenset[str]
    ) -> Verdict | None:
        now = inp.now
        expected |= self._handover_modes
        self._link.update(now, snap.link_ok, inp.telemetry_age_s, inp.heartbeat_age_s)
        if self._link.state == LinkState.LOST or inp.telemetry_age_s >= FAILSAFE_GAP_S:
            self._link_fault_t = now
        check = snap.armed and self._airborne(phase)
        self._failsafe_said_t = max(self._failsafe_said_t, snap.failsafe_said_t)
        if snap.position_ok and not self._position_was_ok:
            self._position_back_t = now
        elif not snap.position_ok and self._position_was_ok:
            self._position_lost_t = now
        self._position_was_ok = snap.position_ok
        said_t = self._failsafe_said_t
        # OFFBOARD again means ours never arrived only until one of ours has shown (PX4 then
        # has it as the intended mode; on ArduPilot OFFBOARD is GUIDED, a pilot's to pick)
        undelivered = self._latched is not None and self._handover_shown is None
        # the position fallback's end counts only where PX4 announced a failsafe for the loss
        grace = self.config.mode_change_grace_s
        told = self._silent_position_fallback and said_t >= self._position_lost_t - grace
        if snap.landed:
            self._landed_t = now
        self._pilot.update(
            now,
            snap.flight_mode,
            expected,
            check,
            self._link_fault_t,
            said_t,
            undelivered,
            self._position_back_t if told else -math.inf,
            snap.position_ok or not told,
        )
        found, known = self._pilot.failsafe_action, self._failsafe
        self._shown_mode = snap.flight_mode.strip().upper()
        blind = found == A.LAND and not snap.position_ok
        if blind:
            # PX4's blind Descend: its Hold cannot run without a position. Not a choice to land
            # here; ours on a lost estimate is HOLD (LAND over the deck, ``_hand_over``).
            found = A.HOLD
        if found is not None and (known is None or found.severity > known.severity):
            self._failsafe, self._failsafe_blind = found, blind
            self._failsafe_announced = self._pilot.failsafe_announced
            self._failsafe_set_t = now
            # an announced hold: from when it showed, or after the hold PX4 said comes first
            self._failsafe_hold_t = self._hold_start(snap)
        elif known == A.LAND and self._blind_descent_ended(snap):
            self._blind_descent_over(snap, now, found == A.HOLD)
        self._shown_hold_t = -math.inf if found is None else self._hold_start(snap)
        lost_with_it = self._position_lost_t <= self._failsafe_set_t + grace
        if self._failsafe == A.LAND and not snap.position_ok and lost_with_it:
            self._failsafe_blind = True  # its LAND was taken up before the health report said
        latched = self._latched
        if latched is not None and self._shown_mode == HANDOVER_MODES.get(latched.action):
            self._handover_shown = latched.action
        in_cone = inp.offset_frac is None or inp.offset_frac <= self.config.descent_cone_frac
        sp = inp.proposed if phase.landing else None
        st = self._steadiness
        st.update(now, None if sp is None else sp.north_m_s, None if sp is None else sp.east_m_s)
        self._target.update(
            now, phase, inp.fresh, in_cone, inp.height_m, inp.altitude_m, st.steady, st.swinging
        )
        self._touchdown.update(now, snap.armed, snap.landed, self._target.over_deck, phase.offboard)
        self._guard.update(now, inp.proposed, self._commanding(phase))
        self._estimator.update(now, snap.position_ok, snap.home_ok, inp.pose_finite)
        self._battery.update(now, inp.battery_frac, inp.battery_v)
        self._camera.update(now, phase.offboard, inp.frame_age_s)
        return self._fence.check(inp.position, inp.velocity)

    def _verdicts(
        self, inp: TickInputs, phase: Phase, fence: Verdict | None
    ) -> list[Verdict | None]:
        """Every rule's opinion in priority order (None: silent, or not applicable here)."""
        airborne, offboard = self._airborne(phase), phase.offboard
        escalating = offboard or self._latched is not None  # HOLD → RETURN after a give-up
        over_deck = self._target.over_deck
        return [
            self._pilot.verdict(),
            self._conflict_verdict() if airborne else None,
            self._touchdown.verdict(),
            self._timeout_verdict(inp.now) if airborne else None,
            self._failsafe_verdict(inp.now) if airborne else None,
            self._link.verdict(inp.now) if airborne else None,
            self._guard.verdict(inp.now) if offboard or self._guard.failed else None,
            self._estimator.verdict(inp.now) if airborne else None,
            self._battery.verdict(over_deck) if airborne else None,
            self._fence_over_deck(fence, inp) if airborne else None,
            self._camera.verdict(inp.now) if escalating and not over_deck else None,
            self._target.verdict(inp.now) if escalating else None,
            self._guard.missing_verdict() if offboard and not over_deck else None,
        ]

    def _fence_over_deck(self, fence: Verdict | None, inp: TickInputs) -> Verdict | None:
        """The geofence's verdict, but none in the final descent over the deck while within
        ``fence_final_allowance_m`` outside it: finishing the landing beats a vertical LAND
        beside a deck that moves on (the battery rule's LOW likewise lets it finish)."""
        c = self.config
        if fence is None or not self._target.over_deck or inp.position is None:
            return fence
        if c.fence_final_allowance_m <= 0.0:
            return fence
        r = math.hypot(inp.position[0], inp.position[1])
        return None if r <= c.fence_radius_m + c.fence_final_allowance_m else fence

    def _arbitrate(
        self, inp: TickInputs, phase: Phase, verdicts: list[Verdict | None]
    ) -> SafetyDecision:
        commanding = self._commanding(phase)
        for verdict in verdicts:
            if verdict is None:
                continue
            if verdict.action in (A.RELEASE, A.DISARM):
                return _decision(verdict, None)
            if verdict.action.hands_over:
                return self._hand_over(verdict)
            if commanding:
                return self._offboard(verdict, inp)
        if self._latched is not None:
            return self._latched
        if not commanding:
            why = "the autopilot flies" if phase == Phase.TAKEOFF else "nothing to command"
            return SafetyDecision(A.CONTINUE, None, f"{phase.value}: {why}", Rule.NOMINAL)
        return self._continue(inp, phase)

    def _conflict_verdict(self) -> Verdict | None:
        """Before the touchdown rule: a disarmed vehicle on the ground that shares our
        vehicle's id must not be taken for our landing."""
        snap = self._last_snapshot
        if snap is None or snap.telemetry_conflict is None:
            return None
        return Verdict(
            Rule.CONFLICT,
            A.HOLD,
            f"conflicting telemetry ({snap.telemetry_conflict}): a second vehicle with the same "
            "system id? holding; nothing it reports can be trusted",
        )

    def _blind_descent_ended(self, snap: VehicleSnapshot) -> bool:
        """PX4 only: its blind descent is over when the estimate is reported back and the
        vehicle shows HOLD. The shown mode, not the pilot rule's failsafe mode: a HOLD of ours
        latched before is an expected mode, which that rule does not report as the failsafe's."""
        holds = MODE_ACTIONS.get(self._shown_mode) == A.HOLD
        fallback = self._silent_position_fallback and self._failsafe_blind
        return fallback and snap.position_ok and holds

    def _blind_descent_over(self, snap: VehicleSnapshot, now: float, reported: bool) -> None:
        """PX4's blind descent, taken up as LAND before the health report said why, has ended:
        the estimate is back and the vehicle holds (the offboard loss's fallback, in silence).
        From here it is the autopilot's HOLD like any other, given up for RETURN after
        ``give_up_hold_s``. Keeping the LAND would leave the vehicle hovering for the pilot: the
        latch only escalates, and a blind LAND is never sent again off the deck (it would land
        on the water). ``reported``: the pilot rule reports the HOLD as the failsafe's (its
        start is then the rule's; else it begins now). A LAND latched by a rule of ours (not
        the failsafe taken up) stays. After a handover the mission reports the ground phase
        and the tracker no longer says "over the deck", so this ends in RETURN there too."""
        self._failsafe, self._failsafe_blind = A.HOLD, False
        self._failsafe_announced = self._pilot.failsafe_announced or not reported
        self._failsafe_set_t = now
        self._failsafe_hold_t = self._hold_start(snap) if reported else now
        latched = self._latched
        if latched is None or latched.action != A.LAND or not self._latched_by_failsafe:
            return
        verdict = self._failsafe_rule(now)
        assert verdict is not None  # self._failsafe is set
        # replaced, never cleared: a mission that has handed over reports the ground phase, and
        # without a latch the vehicle would count as on the ground (``_airborne``)
        self._latched = None
        self._failsafe_issued = verdict
        self._hand_over(verdict)

    def _hold_start(self, snap: VehicleSnapshot) -> float:
        """When the failsafe mode the vehicle shows began to hold (its announced delay after)."""
        p = self._pilot
        if not p.failsafe_announced:
            return p.failsafe_since_t
        return max(p.failsafe_since_t, self._failsafe_said_t + snap.failsafe_hold_s)

    def _failsafe_verdict(self, now: float) -> Verdict | None:
        """The autopilot's own failsafe has the vehicle: its mode is a handover like one of
        ours (latched, escalated as ours are). A HOLD of its own becomes RETURN once the link
        has been back (or the failsafe announced) ``give_up_hold_s``, as after a link loss of
        ours: the landing was abandoned, and nothing else would end the hover but the pilot or
        the battery."""
        self._failsafe_issued = verdict = self._failsafe_rule(now)
        return verdict

    def _failsafe_rule(self, now: float) -> Verdict | None:
        action = self._failsafe
        if action is None:
            return None
        announced = self._failsafe_announced
        kind = "failsafe (announced: not a pilot)" if announced else "link-loss failsafe"
        since = max(self._failsafe_hold_t, self._link_fault_t) if announced else self._link_fault_t
        back_s = now - since
        if action == A.HOLD and back_s >= self.config.give_up_hold_s:
            if announced:
                why = f"has held {back_s:.1f} s (after any hold it announced): the landing "
                why += "was abandoned; returning"
            else:
                why = f"holds and the link has been back {back_s:.1f} s: the landing was "
                why += "abandoned; returning while commands arrive"
            return Verdict(Rule.LINK, A.RETURN, f"the autopilot's {kind} {why}")
        why = "" if announced else " (a link fault, not a pilot)"
        if self._failsafe_blind and action == A.HOLD:
            what = "descends blind (no position estimate: its HOLD cannot run); ours is HOLD"
            return Verdict(Rule.LINK, action, f"the autopilot's {kind} {what}")
        return Verdict(
            Rule.LINK,
            action,
            f"the autopilot's {kind} switched to {HANDOVER_MODES[action]}{why}: its handover",
        )

    @property
    def handover_undelivered(self) -> SafetyAction | None:
        """Our handover, while the vehicle shows a weaker one the autopilot's failsafe made
        instead (ours was lost in a link fault) and the link is OK: send it again. Once the
        vehicle had shown ours, the failsafe came after it and is the autopilot's own choice:
        ours goes again only when that hold has lasted ``give_up_hold_s``, as a HOLD of its own
        would be given up (nothing else would end the hover). A vehicle back in OFFBOARD after
        our handover never got it (``PilotOverride.offboard_again``): it goes again at once. So
        does an escalation of ours while the vehicle still shows an earlier handover of ours
        (the escalation was refused: PX4 refuses Return without a position estimate, and the
        HOLD it then shows is the one we sent before)."""
        found, latched = self._pilot.failsafe_action, self._latched
        if latched is None or self._link.state != LinkState.OK:
            return None
        if self._pilot.offboard_again:
            return latched.action
        if latched.action == A.LAND and self._failsafe_blind and not self._target.over_deck:
            return None  # PX4's blind descent taken up as LAND: not again off the deck (water)
        if latched.action == A.RETURN and self._on_the_ground() is not None:
            return None  # it would take off again (``_hand_over``)
        if found is None:  # an escalation of ours that has never shown (then a pilot's turn)
            shown = self._shown_mode
            earlier = shown in self._handover_modes and shown != HANDOVER_MODES[latched.action]
            return latched.action if earlier and self._handover_shown != latched.action else None
        held_s = self._clock() - max(self._shown_hold_t, self._link_fault_t)
        if self._handover_shown == latched.action and held_s < self.config.give_up_hold_s:
            return None
        return latched.action if found.severity < latched.action.severity else None

    def _timeout_verdict(self, now: float) -> Verdict | None:
        if now <= self._deadline:
            return None
        return Verdict(Rule.TIMEOUT, A.RETURN, f"flight timeout ({self._timeout_s:g} s)")

    def _terminal_verdict(self) -> Verdict | None:
        for verdict in (self._pilot.verdict(), self._touchdown.verdict()):
            if verdict is not None and verdict.action in (A.RELEASE, A.DISARM):
                return verdict
        return None

    def _hand_over(self, verdict: Verdict) -> SafetyDecision:
        trusted = verdict.rule != Rule.CONFLICT  # "over the deck" may be the other vehicle's
        if trusted and self._target.over_deck and verdict.action in (A.HOLD, A.RETURN):
            verdict = Verdict(
                verdict.rule,
                A.LAND,
                f"{verdict.reason}; over the deck in the final descent: landing instead",
            )
        where = self._on_the_ground()
        if verdict.action == A.RETURN and where is not None:
            # a RETURN on the ground would take off from where the vehicle came down (the deck,
            # after PX4's blind descent); PX4 does not (its Return idles when landed), and its
            # land detector disarms the vehicle. Again once it has been off the ground
            # ``touchdown_confirm_s`` (a heave flicks the landed state).
            verdict = Verdict(
                verdict.rule,
                A.HOLD,
                f"{verdict.reason}; but the vehicle {where}: not returning (it would take off "
                "again); holding for the autopilot to disarm",
            )
        latched = self._latched
        if latched is not None and latched.action.severity >= verdict.action.severity:
            return latched
        self._latched = _decision(verdict, None)
        self._latched_by_failsafe = verdict is self._failsafe_issued
        self._handover_modes |= {HANDOVER_MODES[verdict.action]}
        return self._latched

    def _on_the_ground(self) -> str | None:
        """Why the vehicle counts as on the ground for a RETURN (None: it does not)."""
        snap = self._last_snapshot
        if snap is None:
            return None
        if not snap.armed:
            return "is disarmed"
        if self._clock() - self._landed_t < self.config.touchdown_confirm_s:
            return "reports landed"
        return None

    def _yaw(self, inp: TickInputs) -> float | None:
        p = inp.proposed
        if p is not None and p.is_finite() and p.yaw_deg is not None:
            return p.yaw_deg
        return self._yaw_deg if self._yaw_deg is not None else inp.heading_deg

    def _offboard(self, verdict: Verdict, inp: TickInputs) -> SafetyDecision:
        yaw = self._yaw(inp)
        if verdict.action != A.CLIMB_SEARCH:  # STOP (CONTINUE never comes from a rule)
            return SafetyDecision(A.STOP, VelocitySetpoint.zero(yaw), verdict.reason, verdict.rule)
        up = 0.0
        if inp.altitude_m is not None:
            to_go = self.config.search_altitude_m - inp.altitude_m
            up = min(max(to_go * CLIMB_GAIN_PER_S, 0.0), self.config.climb_speed_m_s)
        vn, ve = self._search_horizontal(verdict, inp)
        climb, _ = self._guard.limit(VelocitySetpoint(vn, ve, -up, yaw))
        climb, note = self._fence.clamp(climb, inp.position, False)
        reason = verdict.reason if note is None else f"{verdict.reason}; {note}"
        return SafetyDecision(A.CLIMB_SEARCH, climb, reason, verdict.rule)

    @staticmethod
    def _search_horizontal(verdict: Verdict, inp: TickInputs) -> tuple[float, float]:
        """The lost-target climb's horizontal velocity: the mission's proposal (its search
        around where the lost boat is predicted to be, drifting with it) if it made a finite
        one, else none (climb in place). A blind camera's climb stays in place."""
        sp = inp.proposed
        if verdict.rule != Rule.TARGET or sp is None:
            return 0.0, 0.0
        if not (math.isfinite(sp.north_m_s) and math.isfinite(sp.east_m_s)):
            return 0.0, 0.0
        return sp.north_m_s, sp.east_m_s

    def _continue(self, inp: TickInputs, phase: Phase) -> SafetyDecision:
        sp, yaw = inp.proposed, self._yaw(inp)
        notes: list[tuple[Rule, str]] = []
        if sp is None and self._target.over_deck:
            sp = self._blind_final_descent(yaw)
            notes.append((Rule.TARGET, "final descent with nothing proposed: carrying on down"))
        elif sp is None:  # unreachable: the setpoint rule stops a missing proposal first
            return SafetyDecision(A.STOP, VelocitySetpoint.zero(yaw), "no proposal", Rule.SETPOINT)
        elif self._target.over_deck and not self._target.unsteady:
            self._last_final = sp  # what a blind final descent keeps ...
        elif self._target.over_deck:  # ... never a swing: its first reversals looked steady
            self._last_final = VelocitySetpoint(0.0, 0.0, sp.down_m_s, sp.yaw_deg)
        if sp.yaw_deg is None and yaw is not None:
            sp = replace(sp, yaw_deg=yaw)
        sp, note = self._guard.limit(sp)
        if note is not None:
            notes.append((Rule.LIMITS, note))
        if phase.landing and not self._target.descent_allowed and sp.down_m_s > 0.0:
            sp = replace(sp, down_m_s=0.0)
            notes.append((Rule.TARGET, f"descent paused: {self._pause_reason(inp)}"))
        elif self._target.over_deck and self._target.unsteady and sp.down_m_s > 0.0:
            sp = replace(sp, down_m_s=0.0)
            notes.append((Rule.TARGET, f"final descent paused: {self._swing_reason()}"))
        if not self._target.over_deck:
            floor = not self._target.boat_below
            sp, note = self._fence.clamp(sp, inp.position, floor)
            if note is not None:
                notes.append((Rule.GEOFENCE, note))
        if not notes:
            why = f"{phase.value}: all checks pass ({self._target.describe()})"
            return SafetyDecision(A.CONTINUE, sp, why, Rule.NOMINAL)
        return SafetyDecision(A.CONTINUE, sp, "; ".join(n for _, n in notes), notes[0][0])

    def _blind_final_descent(self, yaw: float | None) -> VelocitySetpoint:
        """Keep the last final-descent horizontal velocity (it was tracking the deck) and go on
        down at no less than ``final_blind_descent_m_s``."""
        last = self._last_final or VelocitySetpoint.zero(yaw)
        down = max(last.down_m_s, self.config.final_blind_descent_m_s)
        return VelocitySetpoint(last.north_m_s, last.east_m_s, down, yaw)

    def _swing_reason(self) -> str:
        s = self._steadiness
        if not s.swinging:
            return f"approach not steady yet (commands over {s.span_s:.2f} s only)"
        if s.variation_m_s <= s.max_m_s:
            return (
                f"approach not steady (the command swung less than {s.window_s:g} s ago): "
                "not descending the final metre"
            )
        return (
            f"approach not steady (the command changed {s.variation_m_s:.2f} m/s in "
            f"{s.span_s:.1f} s > {s.max_m_s:g}): not descending the final metre"
        )

    def _pause_reason(self, inp: TickInputs) -> str:
        if self._target.unsteady:
            return self._swing_reason()
        if not inp.fresh:
            return f"no detection in the last {self.config.max_frame_age_s:g} s"
        return (
            f"boat off-centre ({inp.offset_frac or 0.0:.2f} of the half-image "
            f"> cone {self.config.descent_cone_frac:g})"
        )


def _decision(verdict: Verdict, setpoint: VelocitySetpoint | None) -> SafetyDecision:
    return SafetyDecision(verdict.action, setpoint, verdict.reason, verdict.rule)
