"""What the mission proposes each tick before the supervisor judges it: the search pattern while
no boat is in view, the pixel controller on each new detection, or the tracker's NED command.

With the tracker (``track``, ``landing_target``) the search is flown around a *datum*: where the
estimator last put the deck, drifting with its estimated velocity (``flightapp/search.py``). A
datum is taken when the control loop begins (from what the take-off watch saw) and when an
attempt ends with the boat lost; each time the estimator then starts a new track, seeded with
the datum's velocity. The pixel controllers have no estimate: their search is the expanding
square from where it began, and while the boat is lost they propose nothing (the supervisor's
climb in place) except on an unconfirmed sighting, which they steer toward.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from flightapp.config import AppConfig
from flightapp.estimation.pose_buffer import PoseSample
from flightapp.estimation.target_filter import TargetEstimate
from flightapp.frame_intake import FrameIntake
from flightapp.mission_io import TickInputs, propose, search_setpoint
from flightapp.policy.interface import Controller
from flightapp.policy.track import TargetTracker
from flightapp.safety.config import SafetyConfig
from flightapp.safety.types import VehicleSnapshot, VelocitySetpoint
from flightapp.search import ExpandingSquare
from flightapp.telemetry import TelemetryCache

DATUM_MAX_SIGMA_V_M_S = 1.0
"""The deck's estimated velocity moves the search's datum only if known to this 1-sigma; a less
certain one (a single sighting) leaves the datum where the deck was seen."""
DATUM_PRIOR_MIN_SIGMA_M_S = 0.5
"""The datum's velocity seeds the new track's with at least this 1-sigma: a prior, which the
track's own fixes correct within a second or two."""

Datum = tuple[tuple[float, float], tuple[float, float], float]
"""(north, east) from home, (v_north, v_east) of its drift, the drift's 1-sigma."""


class Steering:
    def __init__(
        self,
        cfg: AppConfig,
        safety: SafetyConfig,
        controller: Controller | TargetTracker,
        home_ned: Callable[[], tuple[float, float, float]] = lambda: (0.0, 0.0, 0.0),
    ) -> None:
        """``home_ned``: the local position the vehicle armed at (the snapshot's origin; the
        estimator works in the autopilot's local frame)."""
        self.cfg, self.safety, self.controller = cfg, safety, controller
        self._home_ned = home_ned
        self.tracker = controller if isinstance(controller, TargetTracker) else None
        self._pixel = None if isinstance(controller, TargetTracker) else controller
        self._search: ExpandingSquare | None = None
        self._fed_seq: int | None = None
        """The last frame whose detection the controller was given (each is given once)."""
        self.tracking = False
        """The tracker's last command was on an estimate of the deck."""

    def deck_ne_m(self, now: float) -> tuple[float, float] | None:
        """The estimated deck position at ``now``; None without an estimate or with a lost one."""
        est = None if self.tracker is None else self.tracker.estimate(now)
        if est is None or est.lost:
            return None
        return (est.north_m, est.east_m)

    def propose(
        self,
        inputs: TickInputs,
        intake: FrameIntake,
        cache: TelemetryCache,
        now: float,
        searching: bool,
    ) -> VelocitySetpoint | None:
        """This tick's proposal; ``searching``: the mission is still looking for the boat."""
        snap = inputs.snapshot
        if self.tracker is not None:
            self.observe(intake, cache, snap.height_m)
            return self._propose_track(self.tracker, snap, now, searching)
        assert self._pixel is not None
        search = self._search_velocity(snap, now) if searching else None
        new = inputs.detection is not None and intake.detection_seq != self._fed_seq
        if new:
            self._fed_seq = intake.detection_seq
        return propose(inputs, self._pixel, search, new)

    def _search_velocity(self, snap: VehicleSnapshot, now: float) -> tuple[float, float] | None:
        here = (snap.position_ned_m[0], snap.position_ned_m[1])
        if not all(math.isfinite(v) for v in here):
            return None
        if self._search is None:
            self._search = self._square(here, now, self._datum(now))
        return self._search.velocity_ne(here, now)

    def _square(
        self, here: tuple[float, float], now: float, datum: Datum | None
    ) -> ExpandingSquare:
        m = self.cfg.mission
        origin, drift, _ = datum or (here, (0.0, 0.0), math.inf)
        return ExpandingSquare(
            origin, m.search_leg_m, m.search_speed_m_s, drift, start_ne_m=here, t0_s=now
        )

    def _datum(self, now: float, est: TargetEstimate | None = None) -> Datum | None:
        """Where the deck is thought to be now and how it moves (the snapshot's frame), from
        the estimator's estimate at ``now`` (``est`` if given) however uncertain; None
        without one."""
        if est is None and self.tracker is not None:
            est = self.tracker.estimate(now)
        if est is None:
            return None
        home = self._home_ned()
        drift, sigma = (est.vn_m_s, est.ve_m_s), est.velocity_sigma_m_s
        if not sigma <= DATUM_MAX_SIGMA_V_M_S:
            drift = (0.0, 0.0)
        return (est.north_m - home[0], est.east_m - home[1]), drift, sigma

    def restart(
        self, snap: VehicleSnapshot, now: float, keep_a_good_track: bool = True
    ) -> dict[str, Any] | None:
        """The controller's fresh start. The pixel controllers forget their history. The
        tracker (the control loop begins, or an attempt ended with the boat unseen for the
        supervisor's ``lost_timeout_s``): with ``keep_a_good_track`` an estimate that is not
        lost is kept and flown on (the supervisor's stop and climb still come first); else a
        search around the datum the estimate gives, and a new track seeded with the datum's
        velocity. The take-off watch's estimate is always restarted: it is a prior for where
        to look, not a track to fly, as a false detection in the climb made confident enough
        would gate the real boat out (seen: a 2 m/s boat, two sightings rejected against a
        track of something else). Resetting a good track is worse: an attempt that ended 1.3 m
        above a 2 m/s deck (the deck filling the view) restarted from close-range fixes that
        measured it slower than it was, and the vehicle came down in the water (in-process,
        2026-12-23). Returns the datum for the log (None: none, and no search until the
        mission asks)."""
        if self.tracker is None:
            self.controller.reset()
            return None
        est = self.tracker.estimate(now)
        if keep_a_good_track and est is not None and not est.lost:
            return None
        datum = self._datum(now, est)
        here = (snap.position_ned_m[0], snap.position_ned_m[1])
        self._search = None
        self.tracker.reset()
        if datum is None or not all(math.isfinite(v) for v in here):
            return None
        self._search = self._square(here, now, datum)
        origin, drift, sigma = datum
        if drift != (0.0, 0.0):
            self.tracker.filter.velocity_prior(*drift, max(DATUM_PRIOR_MIN_SIGMA_M_S, sigma))
        return {"ne": [round(v, 2) for v in origin], "v_ne": [round(v, 2) for v in drift]}

    def observe(
        self,
        intake: FrameIntake,
        cache: TelemetryCache,
        height_m: float | None,
        use: bool = True,
    ) -> bool:
        """Feed the estimator the newest pose and each new detection once (paired with the
        pose at its capture time; ``use`` False: the detection is passed over, not kept for
        later); True if a detection updated the estimate. Nothing to do for the pixel
        controllers."""
        tracker = self.tracker
        if tracker is None:
            return False
        if cache.position is not None and cache.attitude is not None:
            pose = PoseSample.from_telemetry(
                cache.position.t_s, cache.position.value, cache.attitude.value
            )
            if pose.is_finite():
                tracker.on_pose(pose)
        det, seq = intake.detection, intake.detection_seq
        if det is None or seq is None or seq == self._fed_seq:
            return False
        self._fed_seq = seq
        assert intake.detection_t is not None
        if not use:
            return False
        update = tracker.on_detection(det, intake.detection_t, height_m)
        return update is not None and update.applied

    def _propose_track(
        self, tracker: TargetTracker, snap: VehicleSnapshot, now: float, searching: bool
    ) -> VelocitySetpoint | None:
        """``controller.kind: track``: its NED command on the estimator's deck (fed this tick by
        ``observe``). No usable estimate: the search while searching or after a loss (the
        supervisor stops, then climbs along it), else nothing (the supervisor's rules)."""
        cmd = tracker.command(now, snap.height_m)
        self.tracking = cmd.tracking
        if cmd.tracking:
            self._search = None  # any search is over; a later one starts from a new datum
            heading = snap.heading_deg if snap.heading_deg is not None else math.nan
            return VelocitySetpoint(cmd.north_m_s, cmd.east_m_s, cmd.down_m_s, heading)
        if not searching and self._search is None:
            return None
        return search_setpoint(snap, self.safety, self._search_velocity(snap, now))
