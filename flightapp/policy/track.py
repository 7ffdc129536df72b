"""The tracking controller: fly over the deck on the target filter's estimate, descend in a cone.

Horizontal (local NED, m/s)::

    v_cmd = v_deck + kp · (p_deck − p_vehicle) + kd · (v_deck − v_vehicle)

where the correction (the last two terms) is clipped as a vector to ``max_correction_m_s``, the
sum to ``max_speed_m_s``, and the command to within ``max_lead_m_s`` of the vehicle's own
velocity. The first term is the feed-forward: the vehicle moves
with the boat, and the position term only has to remove the offset. Without it (a P-law on the
offset, ``feedforward=False``) a boat at speed v is followed with a steady lag of v/kp, since the
offset is what makes the vehicle move: 2 m at 2 m/s with kp = 1/s, off a 2.6 m deck.

The correction limit (off by default) bounds the vehicle's speed *relative to the boat*, i.e. how
fast the scene slides through the image; the feed-forward is not limited by it. The detector
compares consecutive frames, and in one pixels-mode test an approach at 3.5 m/s lost the boat in
the middle of the image (a 1.5 m/s limit landed it). Over more tests it did not pay: fast mode,
2 m/s boat, 40 tests (seed 79): 90 % at 1.5 m/s, 92 % at 2.0, 100 % without; pixels mode,
12 tests: 92 / 83 / 92 % static, 67 / 67 / 75 % at 2 m/s (1.5 / 2.5 / none).

The lead limit bounds the acceleration the autopilot's velocity loop asks for (about lead / τ:
with the stub's τ = 0.25 s, 0.75 m/s is 3 m/s², a tilt of 17°) and so the tilt of the body-fixed
camera: rolling right to go right turns the camera *left*, away from the boat it is chasing, and a
boat 20° off the axis leaves the 90° image at the tilt limit (35°). Without it a 4 m initial
offset at kp = 1/s asks for a step of 4 m/s and the vehicle tilts 35° on the first step; too
tight a limit and a boat running away at 2 m/s leaves the image before the vehicle catches up.
Fast-mode evaluation, 2 m/s boat, success on the first attempt (seeds 77–79, not the report's):
lead 0.2 m/s 35 %, 0.3 65 %, 0.5 92–95 %, 0.75 98–100 %, 1.0 95–100 %, no limit 93 %.

Vertical (down positive): the descent rate while the horizontal error is inside a cone,

    |p_deck − p_vehicle| ≤ max(cone_min_m, cone_slope · height),

else 0 (hold the height). It is the rule of ArduPilot's ``PLND_XY_DIST_MAX`` (default 2.5 m: "the
vehicle will not start descending if the landing target is further than this"), made to narrow
with height: 2.5 m at 10 m, 0.5 m from 2 m down, so the vehicle only sinks onto the deck when it
is over it, while high up it may descend and converge at the same time.

The estimate is moved to the vehicle sample's time along its own velocity (so an estimate a tick
old still gives the right offset). A missing estimate, or a lost one above ``commit_below_m``,
gives a stop and a hold (zero velocity): what happens next is the mission's and the supervisor's
business. Below ``commit_below_m`` (the final approach: the deck fills the image and the detector
loses it about 1.2 m above it) a lost estimate is still flown, its prediction down to the deck, as
ArduPilot's ``PLND_ALT_MIN`` keeps landing on the last estimate: stopping there would leave the
vehicle hovering while the boat sails away (seen in closed loop, sea state 3: the estimate
became lost 4.4 s into the blind final metre, the vehicle stopped 0.1 m above a deck in a
wave trough, the boat left).

Final approach: below ``commit_below_m`` the descent is ``final_descent_m_s`` (0.7 m/s, PX4's
``MPC_LAND_SPEED``) when that is faster. There the detector misses most frames and the estimate
is a prediction (straight, or since 2026-12-24 along the turn rate seen above
``velocity_above_m``, ``turn_window_s``); a deck turning at 0.2 m/s² (2 m/s on a 20 m circle)
drifts from a straight one by a·t²/2, 2.5 m over the 5 s that 1.5 m take at 0.3 m/s, 0.5 m
over the 2.1 s at 0.7 m/s. Measured 2026-12-15 (``flightapp evaluate --controller track --track-set
final_descent_m_s=0|0.7``, 20 tests × 3, detector error model v2): fast mode, seed 77 (tuning),
turning boat 20 / 5 % → 100 / 100 % (success / first attempt), 2 m/s 100 / 90 → 100 / 100 %,
static 100 / 95 → 100 / 100 %; seed 1000, turning 5 / 0 → 100 / 75 %, 4 m/s 90 / 60 → 90 / 85 %,
the other scenarios unchanged; pixels mode, seed 1000, 10 tests × 3, turning boat 0 / 0 %
(docs/EVALUATION.md) → 100 / 90 %, 2 m/s 100 / 100 %.

Pure and synchronous: a ``TargetEstimate`` and a ``PoseSample`` in, a ``TrackCommand`` out.
:class:`TargetTracker` bundles what one flight needs (pose buffer, measurement, filter, this law)
behind three calls with injected times: ``on_pose``, ``on_detection``, ``command``.
"""

from __future__ import annotations

import collections
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from flightapp.estimation.measurement import (
    CameraGeometry,
    DeckMeasurement,
    MeasurementNoise,
    deck_measurement,
)
from flightapp.estimation.pose_buffer import PoseBuffer, PoseSample
from flightapp.estimation.target_filter import (
    FilterParams,
    TargetEstimate,
    TargetFilter,
    UpdateResult,
)
from flightapp.vision.detection import Detection


@dataclass(frozen=True)
class TrackGains:
    """Gains and limits of :func:`track_command`."""

    kp_per_s: float = 1.0
    """Horizontal speed per metre of offset. With PX4's velocity loop (a first-order lag of
    ~0.25 s) kp = 1/s is critically damped; higher gains pass more of the estimate's noise."""
    kd: float = 0.0
    """Speed per m/s of relative velocity (deck minus vehicle): extra damping. With the
    feed-forward the offset already closes without overshoot at kd = 0."""
    feedforward: bool = True
    """Add the deck's estimated velocity (False: the P-law, for comparison)."""
    max_speed_m_s: float = 5.0
    """Horizontal speed limit: the boat's speed plus room to correct; below PX4's
    ``MPC_XY_VEL_MAX`` (12 m/s), which clips anything faster anyway."""
    max_correction_m_s: float = math.inf
    """Limit of the correction (kp and kd terms, a vector): the speed relative to the boat, so
    the scene's motion in the image (module docstring); off by default."""
    max_lead_m_s: float = 0.75
    """How far the command may differ from the vehicle's velocity (a vector limit): bounds the
    demanded acceleration and the camera's tilt (module docstring); ``math.inf``: no limit."""
    descent_m_s: float = 0.3
    """Descent rate inside the cone (the mission's ``descent_rate_m_s``)."""
    cone_min_m: float = 0.5
    """Horizontal error always allowed for descending (near the deck)."""
    cone_slope: float = 0.25
    """Horizontal error allowed per metre of height (2.5 m at 10 m, ArduPilot's default)."""
    commit_below_m: float = 1.5
    """Below this height a lost estimate is still flown (the safety config's
    ``final_descent_height_m``); 0 never."""
    restart_above_m: float = 2.0
    """Below this height above the deck a detection outside the filter's gate never restarts
    it (``TargetFilter.update(restart=False)``), however many come in a row: close to the deck
    the detector sees part of the hull or the cabin (centre errors of 12–34 px below 2 m,
    correlated from frame to frame, docs/DETECTOR.md), and a boat cannot jump. A restart there
    replaced a track of many seconds by one such detection at rest, and the next ones gave the
    deck 2–7 m/s: seen in the fault campaign's ``boat_turn`` flights (docs/RELIABILITY.md), the
    vehicle then landed on the hull beside the deck. 0: restart at any height. An estimate
    lost meanwhile (no detection accepted for seconds) still starts a new track, at its last
    velocity (``TargetFilter.update``)."""
    velocity_above_m: float = 3.0
    """Below this height above the deck an accepted detection corrects the estimate's velocity
    with only ``velocity_gain_below`` of the Kalman gain (``TargetFilter.update(velocity_gain=)``;
    along the track of a fast deck, see ``along_track_above_m_s``), its position fully; 0: the
    full gain at every height. There one jumpy detection gave a static deck a velocity that
    the vehicle flew and the detections, erring with the vehicle's own motion, kept alive; the
    blind final metre then flew what was left (docs/ESTIMATION.md, "Near the deck, the
    velocity")."""
    velocity_gain_below: float = 0.2
    """0..1: the share of the velocity's Kalman gain below ``velocity_above_m``; 0 corrects the
    position only (the velocity flies on as predicted)."""
    along_track_above_m_s: float = 0.5
    """Below ``velocity_above_m``, a deck estimated at least this fast keeps the full velocity
    gain along its track (a change of speed is learned as before) and ``velocity_gain_below``
    only across it (``TargetFilter.update(along_track_gain=1)``); slower, both ways. 0: off."""
    turn_window_s: float = 3.0
    """Seconds of the estimate's velocity (above ``velocity_above_m``) from which the deck's
    turn rate is taken (:func:`turn_rate_of`) when the vehicle goes below that height; from
    then on the filter predicts along that turn (a coordinated turn, ``TargetFilter.
    turn_rate_rad_s``) instead of a straight line, so the velocity it no longer fully learns
    keeps turning with the deck. 0: off (straight)."""
    final_descent_m_s: float = 0.7
    """Descent rate below ``commit_below_m`` inside the cone (the final approach, which the
    detector sees badly or not at all), if faster than ``descent_m_s``; 0: ``descent_m_s``.
    PX4's own touchdown speed (``MPC_LAND_SPEED`` default 0.7 m/s). Less blind time for the
    estimate's straight-line prediction to drift off a turning deck (module docstring)."""

    def __post_init__(self) -> None:
        for name in (
            "kp_per_s",
            "kd",
            "descent_m_s",
            "cone_min_m",
            "cone_slope",
            "commit_below_m",
            "restart_above_m",
            "velocity_above_m",
            "turn_window_s",
            "along_track_above_m_s",
            "final_descent_m_s",
        ):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"TrackGains.{name}: {v!r} must be finite and >= 0")
        if not (math.isfinite(self.max_speed_m_s) and self.max_speed_m_s > 0):
            raise ValueError(f"TrackGains.max_speed_m_s: {self.max_speed_m_s!r} must be > 0")
        if not 0.0 <= self.velocity_gain_below <= 1.0:
            raise ValueError(
                f"TrackGains.velocity_gain_below: {self.velocity_gain_below!r} must be in [0, 1]"
            )
        for name in ("max_lead_m_s", "max_correction_m_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"TrackGains.{name}: {getattr(self, name)!r} must be > 0")


@dataclass(frozen=True)
class TrackCommand:
    """A velocity setpoint in local NED (m/s, down positive) and why."""

    north_m_s: float
    east_m_s: float
    down_m_s: float
    error_m: float
    """Horizontal distance from the vehicle to the estimated deck centre (nan: no estimate)."""
    cone_m: float
    """The horizontal error allowed for descending at this height."""
    descending: bool
    saturated: bool
    """The horizontal command was clipped (correction, speed or lead limit)."""
    tracking: bool
    """False: no usable estimate, the command is a stop and hold."""
    committed: bool = False
    """Flying a lost estimate in the final approach (below ``commit_below_m``)."""

    @property
    def ned(self) -> tuple[float, float, float]:
        return (self.north_m_s, self.east_m_s, self.down_m_s)


def descent_cone_m(gains: TrackGains, height_m: float | None) -> float:
    """The horizontal error allowed for descending at ``height_m`` (unknown: the minimum)."""
    if height_m is None or not math.isfinite(height_m):
        return gains.cone_min_m
    return max(gains.cone_min_m, gains.cone_slope * max(height_m, 0.0))


def track_command(
    estimate: TargetEstimate | None,
    vehicle: PoseSample,
    height_m: float | None,
    gains: TrackGains | None = None,
) -> TrackCommand:
    """The setpoint for this tick; see the module docstring. ``height_m``: above the deck."""
    g = gains or TrackGains()
    cone = descent_cone_m(g, height_m)
    final = height_m is not None and math.isfinite(height_m) and height_m < g.commit_below_m
    if estimate is None or (estimate.lost and not final):
        return TrackCommand(0.0, 0.0, 0.0, math.nan, cone, False, False, False)
    dt = vehicle.t_s - estimate.t_s
    rel_n = estimate.north_m + estimate.vn_m_s * dt - vehicle.north_m
    rel_e = estimate.east_m + estimate.ve_m_s * dt - vehicle.east_m
    rel_vn = estimate.vn_m_s - vehicle.vn_m_s
    rel_ve = estimate.ve_m_s - vehicle.ve_m_s
    ff = 1.0 if g.feedforward else 0.0
    cn = g.kp_per_s * rel_n + g.kd * rel_vn
    ce = g.kp_per_s * rel_e + g.kd * rel_ve
    correction = math.hypot(cn, ce)
    saturated = correction > g.max_correction_m_s
    if saturated:
        cn, ce = cn * g.max_correction_m_s / correction, ce * g.max_correction_m_s / correction
    vn = ff * estimate.vn_m_s + cn
    ve = ff * estimate.ve_m_s + ce
    speed = math.hypot(vn, ve)
    if speed > g.max_speed_m_s:
        saturated = True
        vn, ve = vn * g.max_speed_m_s / speed, ve * g.max_speed_m_s / speed
    lead_n, lead_e = vn - vehicle.vn_m_s, ve - vehicle.ve_m_s
    lead = math.hypot(lead_n, lead_e)
    if lead > g.max_lead_m_s:
        saturated = True
        k = g.max_lead_m_s / lead
        vn, ve = vehicle.vn_m_s + k * lead_n, vehicle.ve_m_s + k * lead_e
    error = math.hypot(rel_n, rel_e)
    descending = error <= cone
    rate = max(g.final_descent_m_s, g.descent_m_s) if final else g.descent_m_s
    down = rate if descending else 0.0
    return TrackCommand(vn, ve, down, error, cone, descending, saturated, True, estimate.lost)


TURN_MIN_SPEED_M_S = 0.5
"""Below this speed (anywhere in the window) the heading is noise: no turn rate."""
TURN_MAX_RAD_S = 0.5
"""The largest turn rate believed (a 7 m boat at full rudder and 2 m/s turns at 0.2 rad/s)."""


def turn_rate_of(samples: Sequence[tuple[float, float, float]], window_s: float) -> float:
    """The turn rate (rad/s, positive from north towards east) of velocities ``(t_s, vn, ve)``:
    the least-squares slope of their unwrapped heading over the last ``window_s``; 0 when
    they span less than half the window, or any is slower than ``TURN_MIN_SPEED_M_S``.
    Clipped to ±``TURN_MAX_RAD_S``."""
    if window_s <= 0 or not samples:
        return 0.0
    t_end = samples[-1][0]
    recent = [x for x in samples if x[0] >= t_end - window_s]
    if len(recent) < 3 or t_end - recent[0][0] < window_s / 2:
        return 0.0
    a = np.asarray(recent, dtype=np.float64)
    if float(np.hypot(a[:, 1], a[:, 2]).min()) < TURN_MIN_SPEED_M_S:
        return 0.0
    heading = np.unwrap(np.arctan2(a[:, 2], a[:, 1]))
    t = a[:, 0] - a[0, 0]
    slope = float(np.polyfit(t, heading, 1)[0])
    return max(-TURN_MAX_RAD_S, min(TURN_MAX_RAD_S, slope))


class TrackController:
    """:func:`track_command` with its gains bound (the object the mission or evaluation holds)."""

    def __init__(self, gains: TrackGains | None = None) -> None:
        self.gains = gains or TrackGains()
        g = self.gains
        ff = "" if g.feedforward else " no-ff"
        self.name = f"track kp={g.kp_per_s:g} kd={g.kd:g}{ff}"

    def command(
        self, estimate: TargetEstimate | None, vehicle: PoseSample, height_m: float | None
    ) -> TrackCommand:
        return track_command(estimate, vehicle, height_m, self.gains)


class TargetTracker:
    """Pose buffer + detection-to-deck measurement + target filter + :func:`track_command`.

    Feed it, in any order but with true times (one clock, seconds):

    - ``on_pose(sample)`` for every telemetry sample (position + attitude, stamped);
    - ``on_detection(detection, capture_t_s)`` for every detection, with its frame's capture
      time (it is paired with the pose of that instant and applied at that instant);
    - ``command(now_s)`` every control tick: the NED velocity setpoint.

    The camera's height above the deck, for the measurement and the descent cone: the caller's
    ``height_above_deck_m``, else ``deck_down_m − pose.down_m`` when the deck's NED down
    coordinate is known (``deck_down_m``: in the stub, −0.8 m, the freeboard above the water at
    z = 0), else the detection is skipped and the cone is the minimum.
    """

    steps_on_time = True
    """Its command depends on the time stamps, not on how often it is asked: the mission may
    tick it on each new frame (``mission.tick_on_frame``)."""

    def __init__(
        self,
        camera: CameraGeometry,
        gains: TrackGains | None = None,
        filter_params: FilterParams | None = None,
        noise: MeasurementNoise | None = None,
        deck_down_m: float | None = None,
        pose_buffer: PoseBuffer | None = None,
    ) -> None:
        self.camera = camera
        self.controller = TrackController(gains)
        self.name = self.controller.name
        self.filter = TargetFilter(filter_params)
        self.noise = noise
        self.deck_down_m = deck_down_m
        self.poses = pose_buffer or PoseBuffer()
        self.reset()

    def reset(self) -> None:
        """A new attempt: forget the poses, the estimate and the counters."""
        self.poses.clear()
        self.filter.reset()
        self.last_measurement: DeckMeasurement | None = None
        self.last_update: UpdateResult | None = None
        self.unpaired = 0
        """Detections dropped for want of a pose at their capture time (or of a height)."""
        self._velocities: collections.deque[tuple[float, float, float]] = collections.deque()
        """(t, vn, ve) after each update above ``velocity_above_m``, for ``turn_rate_of``."""
        self._near = False

    def _height(self, pose: PoseSample, given: float | None) -> float | None:
        if given is not None:
            return given
        if self.deck_down_m is None:
            return None
        return self.deck_down_m - pose.down_m

    def on_pose(self, sample: PoseSample) -> bool:
        return self.poses.add(sample)

    def on_detection(
        self, detection: Detection, capture_t_s: float, height_above_deck_m: float | None = None
    ) -> UpdateResult | None:
        """Measure and update; None when the detection could not be used (no pose at its
        capture time, no height, a ray above the horizon)."""
        cam = self.camera
        if (detection.image_w_px, detection.image_h_px) != (cam.width_px, cam.height_px):
            raise ValueError(
                f"detection from a {detection.image_w_px}x{detection.image_h_px} image, but the "
                f"tracker's camera is {cam.width_px}x{cam.height_px}"
            )
        pose = self.poses.at(capture_t_s)
        h = None if pose is None else self._height(pose, height_above_deck_m)
        m = None
        if pose is not None and h is not None:
            m = deck_measurement(detection.dx_px, detection.dy_px, pose, h, cam, self.noise)
        if m is None:
            self.unpaired += 1
            return None
        self.last_measurement = m
        g = self.controller.gains
        restart = not (h is not None and h < g.restart_above_m)  # unknown (NaN) height: as before
        near = h is not None and h < g.velocity_above_m
        if near and not self._near:  # going below: the turn of the last seconds, from now on
            self.filter.turn_rate_rad_s = turn_rate_of(self._velocities, g.turn_window_s)
        elif not near:
            self.filter.turn_rate_rad_s = 0.0
        self._near = near
        vgain = g.velocity_gain_below if near else 1.0
        at = 1.0 if near and g.along_track_above_m_s > 0 else None
        self.last_update = self.filter.update(
            m,
            restart=restart,
            velocity_gain=vgain,
            along_track_gain=at,
            along_track_min_speed_m_s=g.along_track_above_m_s,
        )
        if not near and self.last_update.applied and g.turn_window_s > 0:
            x = self.filter.x
            self._velocities.append((self.filter.t_s, float(x[2]), float(x[3])))
            while self._velocities[0][0] < self.filter.t_s - g.turn_window_s:
                self._velocities.popleft()
        return self.last_update

    def estimate(self, now_s: float) -> TargetEstimate | None:
        return self.filter.predict(now_s)

    def command(self, now_s: float, height_above_deck_m: float | None = None) -> TrackCommand:
        """The setpoint at ``now_s`` from the vehicle's state then (the newest pose when the
        buffer cannot say) and the estimate predicted to it."""
        vehicle = self.poses.at(now_s) or self.poses.newest
        if vehicle is None:
            cone = descent_cone_m(self.controller.gains, height_above_deck_m)
            return TrackCommand(0.0, 0.0, 0.0, math.nan, cone, False, False, False)
        h = self._height(vehicle, height_above_deck_m)
        return self.controller.command(self.filter.predict(vehicle.t_s), vehicle, h)
