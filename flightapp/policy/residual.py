"""Residual actor on the tracking controller: the learned policy corrects ``track``'s command.

Each control tick::

    base   = track_command(estimate, vehicle, height)            (flightapp.policy.track)
    obs    = estimate_observation(estimate, vehicle, height, last) (observation v3)
    r      = policy(obs)             residual (forward, right) in m/s, |r| <= scale per axis
    v_cmd  = base.horizontal + r (rotated to NED), clipped to the tracker's max_speed_m_s
    down   = base.down                                            (the descent cone's rule)

The residual is applied only while the estimate is usable (``tracking`` 1 in the observation)
and, for a model trained with a floor (``residual_above_m``), above that height over the deck;
with no estimate, a lost one, the committed final approach on a lost estimate, or below the
floor, the command is ``track``'s own. So the learned part can never fly without an estimate,
and with a policy that outputs 0 the controller *is* ``track`` (the starting point training is
measured against).

Shared by flight (``controller.kind: actor`` with a v3 model: :class:`ResidualTracker` has the
``TargetTracker`` interface the mission already flies) and training (``residual_env``: the same
``observe`` and ``apply``, with the action chosen by the learner between the two).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from flightapp.estimation.measurement import CameraGeometry, MeasurementNoise
from flightapp.estimation.pose_buffer import PoseSample
from flightapp.estimation.target_filter import FilterParams
from flightapp.policy.observation import LAYOUTS, Obs, estimate_observation, level_body_to_ned
from flightapp.policy.track import TargetTracker, TrackCommand, TrackGains

if TYPE_CHECKING:
    from flightapp.policy.actor import OnnxActor

TRACKING = LAYOUTS["v3"].fields.index("tracking")

Policy = Callable[[Obs], NDArray[np.floating]]
"""v3 observation -> residual (forward, right) in m/s."""


@dataclasses.dataclass(frozen=True)
class Observed:
    """What one tick's observation was built from (kept until the residual is applied)."""

    base: TrackCommand
    vehicle: PoseSample | None
    obs: Obs
    height_m: float | None = None
    """Height above the deck the observation was built at (None: unknown)."""

    @property
    def tracking(self) -> bool:
        return bool(self.obs[TRACKING] > 0.5)


class ResidualTracker(TargetTracker):
    """A ``TargetTracker`` whose command is ``track``'s plus the policy's residual."""

    steps_on_time = False
    """The policy was trained at a fixed control period: ticked on the timer only."""

    def __init__(
        self,
        camera: CameraGeometry,
        policy: Policy | None,
        residual_scale_m_s: float,
        gains: TrackGains | None = None,
        filter_params: FilterParams | None = None,
        noise: MeasurementNoise | None = None,
        deck_down_m: float | None = None,
        name: str | None = None,
        residual_above_m: float = 0.0,
    ) -> None:
        if not (math.isfinite(residual_scale_m_s) and residual_scale_m_s > 0):
            raise ValueError(f"residual_scale_m_s: {residual_scale_m_s!r} must be > 0")
        if not (math.isfinite(residual_above_m) and residual_above_m >= 0):
            raise ValueError(f"residual_above_m: {residual_above_m!r} must be >= 0")
        self.residual_above_m = residual_above_m
        """Below this height above the deck, or with the height unknown, the command is
        ``track``'s own (0: no floor, whatever the height)."""
        self.policy = policy
        self.policy_actor: OnnxActor | None = None
        """The model behind ``policy`` when there is one (for the flight summary)."""
        self.residual_scale_m_s = residual_scale_m_s
        super().__init__(camera, gains, filter_params, noise, deck_down_m)
        self.name = name or f"residual on {self.controller.name}"

    def reset(self) -> None:
        super().reset()
        self.last_action = np.zeros(2, np.float32)
        self.last_residual_m_s = (0.0, 0.0)

    def observe(self, now_s: float, height_above_deck_m: float | None = None) -> Observed:
        """``track``'s command at ``now_s`` and the v3 observation of the same instant."""
        base = TargetTracker.command(self, now_s, height_above_deck_m)
        vehicle = self.poses.at(now_s) or self.poses.newest
        if vehicle is None:
            obs = estimate_observation(None, _NOWHERE, height_above_deck_m, self.last_action)
            return Observed(base, None, obs)
        h = self._height(vehicle, height_above_deck_m)
        obs = estimate_observation(self.filter.predict(vehicle.t_s), vehicle, h, self.last_action)
        return Observed(base, vehicle, obs, h)

    def applies(self, observed: Observed) -> bool:
        """Whether a residual is flown on ``observed``: a usable estimate and, with a floor, a
        known height above it (without a floor the height is not looked at: it can read below
        0 over a heaving deck)."""
        if observed.vehicle is None or not observed.tracking:
            return False
        if self.residual_above_m <= 0:
            return True
        h = observed.height_m
        return h is not None and h >= self.residual_above_m

    def apply(self, observed: Observed, action: NDArray[np.floating]) -> TrackCommand:
        """The command for ``action`` (normalised, [-1, 1]², clipped) on ``observed``."""
        a = np.clip(np.asarray(action, np.float64).reshape(2), -1.0, 1.0)
        if not np.all(np.isfinite(a)):
            raise ValueError(f"residual action {a.tolist()} is not finite")
        base, vehicle = observed.base, observed.vehicle
        if vehicle is None or not self.applies(observed):
            self.last_action = np.zeros(2, np.float32)
            self.last_residual_m_s = (0.0, 0.0)
            return base
        self.last_action = a.astype(np.float32)
        fwd, right = (float(x) * self.residual_scale_m_s for x in a)
        rn, re = level_body_to_ned(fwd, right, vehicle.yaw_deg)
        self.last_residual_m_s = (rn, re)
        vn, ve = base.north_m_s + rn, base.east_m_s + re
        speed, limit = math.hypot(vn, ve), self.controller.gains.max_speed_m_s
        saturated = base.saturated
        if speed > limit:
            vn, ve, saturated = vn * limit / speed, ve * limit / speed, True
        return dataclasses.replace(base, north_m_s=vn, east_m_s=ve, saturated=saturated)

    def command(self, now_s: float, height_above_deck_m: float | None = None) -> TrackCommand:
        observed = self.observe(now_s, height_above_deck_m)
        if self.policy is None or not self.applies(observed):
            return self.apply(observed, np.zeros(2))
        r = np.asarray(self.policy(observed.obs), np.float64).reshape(2)
        return self.apply(observed, r / self.residual_scale_m_s)


def actor_policy(actor: OnnxActor) -> Policy:
    """The ONNX residual as a ``Policy`` (one observation -> (forward, right) m/s)."""
    if not actor.residual:
        raise ValueError(f"{actor.path.name}: layout {actor.meta.layout.version}, not a residual")

    def policy(obs: Obs) -> NDArray[np.floating]:
        return actor.predict(obs[None, :])[0]

    return policy


def recorded_gains(meta: dict[str, Any]) -> TrackGains:
    """The gains a residual model was trained on, from its metadata (``residual.gains``). A model
    exported before ``final_descent_m_s``, ``restart_above_m``, ``velocity_above_m`` or
    ``turn_window_s`` existed was trained without them (0: a plain descent rate; a filter
    restarting at any height, learning the velocity with its full gain and predicting straight
    at every height)."""
    gains = dict(meta["residual"]["gains"])
    for name in ("final_descent_m_s", "restart_above_m", "velocity_above_m", "turn_window_s"):
        gains.setdefault(name, 0.0)
    return TrackGains(**gains)


def recorded_floor_m(meta: dict[str, Any]) -> float:
    """The height below which a residual model flies ``track``'s own command, from its metadata
    (``residual.above_m``; a model exported before the floor existed has none: 0)."""
    return float(meta["residual"].get("above_m", 0.0))


_NOWHERE = PoseSample(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def feed_tracker(tracker: TargetTracker, info: dict[str, Any]) -> None:
    """Give the tracker what the environment's step saw (``LandingEnv``'s ``info``): every pose
    (its substeps, as telemetry) and every camera frame's detection at its capture time."""
    for pose in info["poses"]:
        tracker.on_pose(pose)
    tracker.on_pose(info["pose"])  # the same instant as the last substep's: ignored then
    for t_s, detection in info["detections"]:
        if detection is not None:
            tracker.on_detection(detection, t_s)
