"""The mission's control loop (``Mission`` runs it once the vehicle is in offboard): every tick
the camera's newest frame, the proposal, the supervisor's decision carried out, the record.

The supervisor's decision is applied every tick and cannot be bypassed; after a handover to the
autopilot the loop keeps consulting it (HOLD → RETURN → LAND) until the vehicle is disarmed.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable
from typing import TYPE_CHECKING

from flightapp.deck_check import DeckAltitude, is_centred
from flightapp.detection_gate import DetectionGate
from flightapp.errors import FlightappError
from flightapp.frame_intake import FrameIntake, Offload, next_frame
from flightapp.handover import LINK_GONE_S
from flightapp.mission_io import TickInputs, snapshot_of
from flightapp.mission_precland import DescentGate
from flightapp.mission_preflight import disarmed, leave_offboard_after_landing
from flightapp.mission_types import SAFETY_PHASE, Outcome, Phase
from flightapp.safety.types import (
    HANDOVER_MODES,
    SafetyAction,
    SafetyDecision,
    VehicleSnapshot,
    VelocitySetpoint,
)
from flightapp.steering import Steering
from flightapp.takeoff_watch import watch_takeoff
from flightapp.telemetry import TelemetryCache
from flightapp.ticklog import TickLog
from flightapp.vision.detection import Detection
from flightapp.vision.sources import FrameSource

if TYPE_CHECKING:
    from flightapp.mission import Mission

log = logging.getLogger("flightapp.mission")

ABORT_WAIT_S = 300.0
"""After an abort, how long to watch the autopilot's return/land before giving up watching."""
RANGEFINDER_MAX_AGE_S = 0.5
"""A rangefinder reading older than this is not used for the deck's altitude (as telemetry's
``height_m``)."""


class ControlLoop:
    def __init__(self, mission: Mission, offload: Offload) -> None:
        m = self.m = mission
        self.cfg, self.vehicle, self.supervisor, self.clock = (
            m.cfg,
            m.vehicle,
            m.supervisor,
            m.clock,
        )
        self.safety, self.controller, self.detector = m.safety, m.controller, m.detector
        self.operator, self.video, self.precland = m.operator, m.video, m.precland
        self._handover = m.handover
        self.intake = FrameIntake(m.camera, m.detector, offload, m.event)
        self.steering = Steering(m.cfg, m.safety, m.controller, lambda: m.home_ned)
        self._deck = DeckAltitude()
        self._gate = DetectionGate(m.safety.final_jump_max_m, m.cfg.camera.hfov_deg, m.event)
        self._ticks = TickLog(m.flog, m.t0)
        self._expected_mode = "OFFBOARD"
        self._attempt = 0
        """The supervisor's attempt the controller's history belongs to."""
        self._loop_t = float("nan")
        """When this control-loop iteration began (tick intervals: the control rate)."""
        self._first_seq = -1
        """The newest frame looked at before the loop began (the take-off's)."""
        self._waiter: FrameSource | None = None
        """The camera, when ticks follow its frames (``mission.tick_on_frame``)."""
        tracker = self.steering.tracker  # the pixel controllers are stepped at a fixed rate
        on_time = tracker is not None and tracker.steps_on_time
        if m.cfg.mission.tick_on_frame and on_time and isinstance(m.camera, FrameSource):
            self._waiter = m.camera

    @property
    def watches_takeoff(self) -> bool:
        """The estimator (``track``, ``landing_target``) is fed during the take-off."""
        return self.steering.tracker is not None

    async def watch_takeoff(
        self, what: str, done: Callable[[TelemetryCache], bool], timeout_s: float
    ) -> None:
        """The take-off watch (``flightapp/takeoff_watch.py``) on this loop's camera, detector
        and estimator."""
        await watch_takeoff(self, what, done, timeout_s)

    async def run(self) -> None:
        """Tick until the supervisor says the flight is over (DISARM, RELEASE) or, after a
        handover to the autopilot, until the vehicle is disarmed. After a handover the
        supervisor is still consulted every tick: it may escalate HOLD → RETURN → LAND."""
        period = 1.0 / self.cfg.mission.control_rate_hz
        self._first_seq = self.intake.last_seq
        if self.steering.tracker is not None:  # a search around what the take-off saw
            snap = snapshot_of(self.vehicle.cache, self.clock.now(), self.m.home_ned)
            self._restart(snap, self.clock.now(), "take-off", keep_a_good_track=False)
        self.supervisor.start_flight_timer(self.cfg.mission.flight_timeout_s)
        next_t = self.clock.now()
        while True:
            now = self._loop_t = self.clock.now()
            try:
                decision = await self._tick(now)
            except (FlightappError, asyncio.CancelledError):
                raise
            except Exception as e:  # a broken part is an input to the supervisor
                log.exception("fault in a control tick")
                decision = self.supervisor.on_fault(f"{type(e).__name__}: {e}")
                self.m.event("fault", error=f"{type(e).__name__}: {e}")
            try:
                done = await self._apply(decision, now)
            finally:
                self._ticks.write()  # after the send, so the record has the time it went out
            if done:
                return
            h = self._handover
            if h.action is not None and disarmed(self.vehicle.cache):
                self.m.finish(Outcome.ABORTED, h.reason)
                return
            if h.link_gone(now):
                self.m.finish(
                    Outcome.ERROR, f"{h.reason}; no link to the vehicle for {LINK_GONE_S:g} s"
                )
                return
            if now - h.since_t > ABORT_WAIT_S:
                self.m.finish(
                    Outcome.ERROR, f"{h.reason}; the vehicle did not land within {ABORT_WAIT_S:g} s"
                )
                return
            if self._waiter is not None:
                await next_frame(self.clock, self._waiter, self.intake.last_seq, now, period)
                continue
            next_t += period
            await self.clock.sleep(max(0.0, next_t - self.clock.now()))

    async def _tick(self, now: float) -> SafetyDecision:
        intake = self.intake
        await intake.update()
        # The detector took time and telemetry kept arriving: stamp the snapshot after it, or
        # fresh telemetry would look as if it came from the future.
        now = self.clock.now()
        cache = self.vehicle.cache
        snap = snapshot_of(cache, now, self.m.home_ned)
        det_age = intake.detection_age(now)
        fresh = det_age is not None and det_age <= self.safety.max_frame_age_s
        # The descent's attempt begins on a boat seen in offboard: one seen in the take-off
        # (``watch_takeoff``) is the estimator's, and the approach to it is still the search.
        seen = fresh and intake.detection_seq is not None and intake.detection_seq > self._first_seq
        if seen and self.m.phase == Phase.ACQUIRE:
            self.m.enter(Phase.TRACK, "boat in view")
        det = intake.detection if fresh else None
        self._gate.observe(cache)
        if det is not None and not self._admitted(det, snap):
            det = None  # a jump in the final descent: as if this frame showed no boat
        inputs = TickInputs(det, snap, self.cfg, self.safety)
        proposal = None
        steering = self.steering
        if self._handover.action is None:
            searching = self.m.phase == Phase.ACQUIRE
            proposal = steering.propose(inputs, intake, cache, now, searching)
            if self.precland is not None and steering.tracker is not None and steering.tracking:
                await self.precland.stream(steering.tracker, snap.height_m, now)
        decision = self.supervisor.decide(
            snap,
            proposal,
            det_age,
            intake.frame_age(now),
            self._expected_mode,
            SAFETY_PHASE[self.m.phase],
            inputs.detection,
        )
        if snap.landed and self.m.phase == Phase.TRACK:
            self.m.enter(Phase.TOUCHDOWN, "the autopilot reports landed")
        if self.supervisor.attempt != self._attempt:  # a new landing attempt: fresh history
            first, self._attempt = self._attempt == 0, self.supervisor.attempt
            # ...but the estimator's first attempt is the flight so far: what it learnt of the
            # deck in the search (its velocity, above all) is kept.
            if not (first and self.steering.tracker is not None):
                self._restart(snap, now, f"attempt {self._attempt}")
            self.m.event("attempt", number=self._attempt)
        self._record(now, inputs, proposal, decision)
        return decision

    def _admitted(self, det: Detection, snap: VehicleSnapshot) -> bool:
        """The final descent's jump gate, with the pose at the frame's capture
        (``flightapp/detection_gate.py``)."""
        intake = self.intake
        seq = intake.detection_seq
        assert seq is not None
        over_deck = self.supervisor.over_deck
        return self._gate.admitted(det, seq, intake.detection_t, snap.height_m, over_deck)

    def _restart(
        self, snap: VehicleSnapshot, now: float, why: str, keep_a_good_track: bool = True
    ) -> None:
        """The controller's fresh start (``Steering.restart``)."""
        datum = self.steering.restart(snap, now, keep_a_good_track)
        if datum is not None:
            self.m.event("search_datum", after=why, **datum)

    def _record(
        self,
        now: float,
        inputs: TickInputs,
        proposal: VelocitySetpoint | None,
        decision: SafetyDecision,
    ) -> None:
        """What the tick saw and did: the deck's altitude, the tick log, the operator, video."""
        snap, det_now, intake = inputs.snapshot, inputs.detection, self.intake
        if self.m.phase in (Phase.TRACK, Phase.TOUCHDOWN):
            rf = self.vehicle.cache.rangefinder_m
            ok = rf is not None and rf.age_s(now) <= RANGEFINDER_MAX_AGE_S
            centred = det_now is not None and is_centred(
                det_now.dx_px, det_now.dy_px, det_now.image_w_px
            )
            self._deck.observe(
                now, -snap.position_ned_m[2], rf.value if rf and ok else None, centred
            )
        tracker = self.steering.tracker
        estimate = None if tracker is None else tracker.estimate(now)
        detection = (intake.detection, intake.detection_t, intake.detection_seq)
        self._ticks.build(
            now, self._loop_t, self.m.phase.value, snap, detection, proposal, decision, estimate
        )
        if self.operator is not None:
            self.operator.tick(now, self.m.phase.value, snap, det_now, decision, tracker)
        if self.video is not None:
            v = (intake.seen_frame, self.detector, self.m.phase.value, snap, det_now)
            self.video.observe(now, *v, decision, self.controller)

    def _off_deck(self) -> str | None:
        now = self.clock.now()
        snap = snapshot_of(self.vehicle.cache, now, self.m.home_ned)
        return self._deck.off_deck_reason(-snap.position_ned_m[2], now)

    async def _apply(self, d: SafetyDecision, now: float) -> bool:
        """Carry out the supervisor's decision; True when the mission is over."""
        a = d.action
        if a.commands_offboard:
            assert d.setpoint is not None
            if self.precland is not None:
                track = self.m.phase == Phase.TRACK
                gate = DescentGate(
                    self.steering.tracking,
                    self.supervisor.descent_allowed,
                    self.steering.deck_ne_m(now),
                )
                skip, mode = await self.precland.before_send(d, gate, track, now)
                self._expected_mode = mode or self._expected_mode
                if skip:
                    return False
            await self._send(d.setpoint, now)
            return False
        h = self._handover
        if a == SafetyAction.RELEASE:
            if h.action is None:  # anything MAVSDK still resends is then a stop
                await self._send(VelocitySetpoint.zero(), now)
            self.m.enter(Phase.ABORTED, d.reason)
            self.m.finish(Outcome.ABORTED, d.reason)
            return True
        if a == SafetyAction.DISARM:
            if not disarmed(self.vehicle.cache):
                await self.vehicle.disarm()
            await leave_offboard_after_landing(
                self.vehicle, self.m.event, self.cfg.vehicle.autopilot.value
            )
            landed_here = h.action is None
            reason = d.reason if landed_here else h.reason
            conflicts = self.vehicle.cache.conflict_total
            if landed_here and conflicts:  # a landing we cannot vouch for is not claimed
                landed_here = False
                reason = f"{d.reason}, but {conflicts} telemetry conflicts this flight"
            off_deck = self._off_deck() if landed_here else None
            self.m.enter(Phase.DISARMED, d.reason)
            if off_deck is not None:  # landed, but not where the deck was (deck_check.py)
                self.m.finish(Outcome.ERROR, f"{d.reason}, but {off_deck}")
                return True
            self.m.finish(Outcome.LANDED if landed_here else Outcome.ABORTED, reason)
            return True
        if a != h.action:  # a first handover, or an escalation (HOLD → RETURN → LAND)
            if h.action is None:
                self.m.enter(Phase.ABORTED, d.reason)
            self._expected_mode = HANDOVER_MODES[a]
            if self.precland is not None:
                self.precland.handed_over()
            await h.give(a, d.reason, now)
        elif self.supervisor.handover_undelivered is not None:
            shown = self.vehicle.cache.flight_mode
            await h.resend(None if shown is None else shown.value, now)
        return False

    async def _send(self, sp: VelocitySetpoint, now: float) -> None:
        await self.vehicle.send_velocity(sp)
        self._ticks.sent_t = self.clock.now()
