"""What the mission proposes each tick before the supervisor judges it: the search pattern while
no boat is in view, the pixel controller on each new detection, or the tracker's NED command."""

from __future__ import annotations

import math
from typing import Any

from flightapp.config import AppConfig
from flightapp.estimation.pose_buffer import PoseSample
from flightapp.frame_intake import FrameIntake
from flightapp.mission_io import TickInputs, propose, search_setpoint
from flightapp.policy.interface import Controller
from flightapp.policy.track import TargetTracker
from flightapp.safety.config import SafetyConfig
from flightapp.safety.types import VehicleSnapshot, VelocitySetpoint
from flightapp.search import ExpandingSquare
from flightapp.telemetry import TelemetryCache


class Steering:
    def __init__(
        self, cfg: AppConfig, safety: SafetyConfig, controller: Controller | TargetTracker
    ) -> None:
        self.cfg, self.safety, self.controller = cfg, safety, controller
        self.tracker = controller if isinstance(controller, TargetTracker) else None
        self._pixel = None if isinstance(controller, TargetTracker) else controller
        self._search: ExpandingSquare | None = None
        self._fed_seq: int | None = None
        """The last frame whose detection the controller was given (each is given once)."""
        self.tracking = False
        """The tracker's last command was on an estimate of the deck."""

    def propose(
        self,
        inputs: TickInputs,
        intake: FrameIntake,
        cache: TelemetryCache,
        now: float,
        searching: bool,
    ) -> VelocitySetpoint | None:
        """This tick's proposal; ``searching``: the mission is still looking for the boat."""
        search = self._search_velocity(inputs.snapshot) if searching else None
        if self.tracker is not None:
            return self._propose_track(self.tracker, intake, cache, inputs.snapshot, now, search)
        assert self._pixel is not None
        new = inputs.detection is not None and intake.detection_seq != self._fed_seq
        if new:
            self._fed_seq = intake.detection_seq
        return propose(inputs, self._pixel, search, new)

    def _search_velocity(self, snap: VehicleSnapshot) -> tuple[float, float] | None:
        here = (snap.position_ned_m[0], snap.position_ned_m[1])
        if self._search is None:
            m = self.cfg.mission
            self._search = ExpandingSquare(here, leg_m=m.search_leg_m, speed_m_s=m.search_speed_m_s)
        return self._search.velocity_ne(here)

    def _propose_track(
        self,
        tracker: TargetTracker,
        intake: FrameIntake,
        cache: TelemetryCache,
        snap: Any,
        now: float,
        search_ne_m_s: tuple[float, float] | None,
    ) -> VelocitySetpoint | None:
        """``controller.kind: track``: feed the estimator the newest pose and each new detection
        once (paired with the pose at its capture time), and fly its NED command. No estimate
        yet: the search; an estimate lost: nothing (the supervisor's lost-target rules)."""
        if cache.position is not None and cache.attitude is not None:
            pose = PoseSample.from_telemetry(
                cache.position.t_s, cache.position.value, cache.attitude.value
            )
            if pose.is_finite():
                tracker.on_pose(pose)
        det, seq = intake.detection, intake.detection_seq
        if det is not None and seq is not None and seq != self._fed_seq:
            self._fed_seq = seq
            assert intake.detection_t is not None
            tracker.on_detection(det, intake.detection_t, snap.height_m)
        cmd = tracker.command(now, snap.height_m)
        self.tracking = cmd.tracking
        if not cmd.tracking:
            return search_setpoint(snap, self.safety, search_ne_m_s)
        heading = snap.heading_deg if snap.heading_deg is not None else math.nan
        return VelocitySetpoint(cmd.north_m_s, cmd.east_m_s, cmd.down_m_s, heading)
