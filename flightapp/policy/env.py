"""Gymnasium environment: land on the boat with one downward camera, on the shared world.

The physics is ``sitl_stub.world.World`` (the same world the MAVLink stub flies); this module only
places the boat, turns actions into velocity commands, asks what the detector would see, and
scores. The observation and the action scaling are the shared ones of ``observation.py``.

Two observation modes:

- ``pixels``: every step the camera frame is rendered (``sitl_stub.render.Renderer``) and the real
  detector (``flightapp.vision.detector.BoatDetector``) runs on it: faithful to the paper.
- ``fast``: the true boat position is projected through the (tilted) camera and passed through the
  detector's measured error model (dropouts, noise, outliers; ``flightapp.vision.error_model``),
  correlated from frame to frame within an episode (``flightapp.vision.error_trace``).

One step (``control_period_s``): the action [-1, 1]² is scaled to a
horizontal velocity in the level body frame, the descent rate is constant, and the world advances
in substeps of at most ``max_substep_s``; the command reaches the vehicle ``latency_s`` late.
``step_velocity`` is the same step under a NED velocity (m/s, down positive) instead of an action,
for controllers that fly their own estimate and descent rule (``flightapp.policy.track``); its
observation carries the command, normalised and clipped, as the last action.

Besides the observation, ``info`` has what the flying app would have: ``pose`` (the vehicle's
state now, a ``flightapp.estimation.PoseSample``, as telemetry), ``poses`` (one per substep since
the last step, in time order), ``detections`` (``(capture time, Detection or None)`` for every
camera frame since the last step: pixels mode sees ``frames_per_step`` frames a step) and ``t_s``.

Episode (the paper's rules; ``terminated`` vs ``truncated`` as Gymnasium defines them):

- ``terminated``: the vehicle touched down (on the deck: success, +250; elsewhere: lost, -10) or
  the boat was lost (no detection for more than ``lost_after_s``: -10).
- ``truncated``: ``max_steps`` steps (the paper: 1000 in training, 2000 in evaluation).

Boat placement: phase 1, one fixed position; phase 2, uniform within ±``boat_range_m`` north and
east of the vehicle with a uniform random heading (the paper's two training phases).
``reset(options={"placement": Placement(...)})`` fixes a test's initial condition instead.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from flightapp.estimation.pose_buffer import PoseSample
from flightapp.policy.env_config import (
    Detector,
    EnvConfig,
    ErrorModel,
    Placement,
    default_detector,
)
from flightapp.policy.interface import HorizontalVelocity
from flightapp.policy.observation import ActionScaling, ObservationBuilder, get_layout
from flightapp.policy.reward import LOST_D_PX, RewardKind, reward
from flightapp.vision.detection import Detection
from flightapp.vision.error_model import DetectorErrorModel
from flightapp.vision.error_trace import episode_errors
from sitl_stub.boat import BoatMotion, BoatParams, initial_boat
from sitl_stub.camera_model import CameraParams
from sitl_stub.render import GroundTruth, frame_inputs, ground_truth
from sitl_stub.vehicle import initial_vehicle
from sitl_stub.wind import WindParams
from sitl_stub.world import Contact, PadParams, World, WorldParams

__all__ = ["EnvConfig", "ErrorModel", "LandingEnv", "Placement"]


class LandingEnv(gym.Env[NDArray[np.float32], NDArray[np.float32]]):
    metadata = {"render_modes": []}  # noqa: RUF012 - Gymnasium's convention

    def __init__(
        self,
        config: EnvConfig | None = None,
        error_model: ErrorModel | None = None,
        detector_factory: Callable[[], Detector] | None = None,
    ) -> None:
        self.config = c = config or EnvConfig()
        self.error_model: ErrorModel = error_model or DetectorErrorModel.load()
        self.detector_factory = detector_factory or default_detector
        self.scaling = ActionScaling(c.max_speed_m_s, c.max_delta)
        self.camera = CameraParams(c.image_w_px, c.image_h_px, c.hfov_deg)
        self.builder = ObservationBuilder(
            get_layout(c.layout), c.image_w_px, c.image_h_px, c.max_missed, c.blind_below_m
        )
        low, high = self.builder.low, self.builder.high
        self.observation_space = gym.spaces.Box(low, high, dtype=np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.latency_s = self.error_model.latency_s + c.extra_latency_s
        """This episode's command latency (``reset`` sets it from the placement)."""
        self.descent_m_s = c.descent_m_s
        """This episode's descent rate (``step``; ``reset`` sets it from the placement)."""
        self.phase = c.phase
        self.world: World | None = None
        self._truth: tuple[World, float, GroundTruth] | None = None

    # -- episode -------------------------------------------------------------------------------
    def draw_placement(self) -> Placement:
        c, rng = self.config, self.np_random
        if self.phase == 1:
            ne, heading = c.fixed_boat_ne_m, math.radians(c.fixed_boat_heading_deg)
        else:
            r = c.boat_range_m
            ne = (float(rng.uniform(-r, r)), float(rng.uniform(-r, r)))
            heading = float(rng.uniform(0.0, 2 * math.pi))
            if c.boat_heading_deg is not None:  # drawn all the same: the same draws follow
                heading = math.radians(c.boat_heading_deg)
        placement = Placement(
            boat_ne_m=ne,
            boat_heading_rad=heading,
            boat_speed_m_s=float(rng.uniform(*c.boat_speed_m_s)),
            world_seed=int(rng.integers(0, 2**31 - 1)),
            sea_state=int(rng.integers(c.sea_state[0], c.sea_state[1] + 1)),
            wind_speed_m_s=float(rng.uniform(*c.wind_speed_m_s)),
            wind_from_deg=float(rng.uniform(0.0, 360.0)),
        )
        # Drawn last and only when asked for: the draws above stay those of earlier runs.
        if c.descent_range_m_s is not None:
            placement.descent_m_s = float(rng.uniform(*c.descent_range_m_s))
        if c.extra_latency_range_s is not None:
            placement.extra_latency_s = float(rng.uniform(*c.extra_latency_range_s))
        return placement

    def _build_world(self, p: Placement) -> World:
        c = self.config
        moving = p.boat_speed_m_s > 0 or bool(p.boat_speed_profile)
        motion = BoatMotion.STRAIGHT if moving else BoatMotion.STATIC
        turn_rad_s = 0.0
        if c.boat_turn_radius_m != 0 and p.boat_speed_m_s > 0:
            motion, turn_rad_s = BoatMotion.CIRCLE, p.boat_speed_m_s / c.boat_turn_radius_m
        boat = BoatParams(
            motion=motion,
            speed_m_s=p.boat_speed_m_s,
            turn_rate_rad_s=turn_rad_s,
            sea_state=p.sea_state,
            speed_profile=p.boat_speed_profile,
            accel_m_s2=c.boat_accel_m_s2 if p.boat_speed_profile else 0.0,
        )
        params = WorldParams(
            boat=boat,
            wind=WindParams(p.wind_speed_m_s, p.wind_from_deg, c.gust_sigma_m_s),
            camera=self.camera,
            pad=PadParams(north_m=1e4, east_m=1e4),  # no launch pad under the test
            seed=p.world_seed,
        )
        vehicle = initial_vehicle((0.0, 0.0, -c.start_altitude_m), 0.0)
        return World(params, vehicle, initial_boat(boat, *p.boat_ne_m, p.boat_heading_rad))

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        super().reset(seed=seed)
        placement = (options or {}).get("placement") or self.draw_placement()
        self.placement = placement
        c, p = self.config, placement
        self.descent_m_s = c.descent_m_s if p.descent_m_s is None else p.descent_m_s
        extra = c.extra_latency_s if p.extra_latency_s is None else p.extra_latency_s
        self.latency_s = self.error_model.latency_s + extra
        self.world = self._build_world(placement)
        self._commands: list[tuple[float, NDArray[np.float64]]] = [(-1.0, np.zeros(3))]
        self._poses: list[PoseSample] = [self.vehicle_pose()]
        self._detections: list[tuple[float, Detection | None]] = []
        self.builder.reset()
        self._errors = episode_errors(self.error_model)  # fast mode: errors correlated in time
        self.steps, self.prev_d_px = 0, None
        self.speed_sum = 0.0
        if self.config.mode == "pixels":
            from sitl_stub.render import Renderer, RenderParams

            rp = RenderParams() if self.config.render_noise else RenderParams.clean()
            self._renderer = Renderer(self.camera, self.world.params.boat, rp, placement.world_seed)
            self._detector = self.detector_factory()
        # Acquire: hover until the detector reports the boat (a stateful detector needs frames).
        obs, detection = None, None
        for _ in range(20):
            detection = self._detect_frame()
            obs = self.builder.observe(detection, self.height_m())
            if obs is not None:
                break
            self._advance(np.zeros(3))
        if obs is None:
            obs = np.zeros(self.builder.layout.dim, np.float32)
        self.prev_d_px = self._d_px(obs)
        if self.config.reward_on_truth:
            t = self.truth()
            self.prev_d_px = math.hypot(t.dx_px, t.dy_px)
        self._obs = obs
        return obs, self._info(detection, None)

    def step(
        self, action: NDArray[np.float32]
    ) -> tuple[NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        assert self.world is not None, "call reset() first"
        w = self.world
        a = self.scaling.command(action, self.builder.last_action)
        if not self.builder.fresh:  # the observation was held: hold the command (as in flight)
            a = self.builder.held_action()
        change = float(np.abs(a - self.builder.last_action).sum())
        self.builder.record_action(a)
        v = self.scaling.to_velocity(a)
        yaw = float(w.vehicle.yaw_rad)
        cy, sy = math.cos(yaw), math.sin(yaw)
        north = cy * v.forward_m_s - sy * v.right_m_s
        east = sy * v.forward_m_s + cy * v.right_m_s
        self._new_step()
        self._advance(np.array([north, east, self.descent_m_s]))
        self.steps += 1
        self.speed_sum += math.hypot(v.forward_m_s, v.right_m_s)
        return self._conclude(change)

    def step_velocity(
        self, ned_m_s: tuple[float, float, float] | NDArray[np.floating]
    ) -> tuple[NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        """One step under a velocity command in local NED (m/s, down positive) instead of an
        action: no action scaling, no hold on a held observation, the controller's own descent
        rate. Observation, reward and termination are those of ``step``; the observation's last
        action is the command in the level body frame over ``max_speed_m_s``, clipped."""
        assert self.world is not None, "call reset() first"
        cmd = np.asarray(ned_m_s, dtype=np.float64).reshape(3)
        if not np.all(np.isfinite(cmd)):
            raise ValueError(f"step_velocity: non-finite command {cmd.tolist()}")
        yaw = float(self.world.vehicle.yaw_rad)
        cy, sy = math.cos(yaw), math.sin(yaw)
        fwd, right = cy * cmd[0] + sy * cmd[1], -sy * cmd[0] + cy * cmd[1]
        a = self.scaling.to_command(HorizontalVelocity(float(fwd), float(right)))
        change = float(np.abs(a - self.builder.last_action).sum())
        self.builder.record_action(a)
        self._new_step()
        self._advance(cmd)
        self.steps += 1
        self.speed_sum += math.hypot(float(cmd[0]), float(cmd[1]))
        return self._conclude(change)

    def _new_step(self) -> None:
        self._poses, self._detections = [], []

    def _conclude(
        self, change: float
    ) -> tuple[NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        """After the world advanced: detect, observe, score, end or go on."""
        assert self.world is not None
        c, w = self.config, self.world
        detection: Detection | None = None
        outcome = None
        if w.contact != Contact.AIR:
            td = w.touchdowns[-1]
            outcome = "deck" if td.on_deck else f"touchdown_{td.surface.value}"
            obs, d_px = self._last_obs(), 0.0 if td.on_deck else LOST_D_PX
        else:
            detection = self._detect_frame()
            seen = self.builder.observe(detection, self.height_m())
            if seen is None:
                outcome, obs, d_px = "lost", self._last_obs(), LOST_D_PX
            else:
                obs, d_px = seen, self._d_px(seen)
                if c.reward_on_truth:
                    t = self.truth()
                    d_px = math.hypot(t.dx_px, t.dy_px)
        landed = outcome == "deck"
        kind = RewardKind(c.reward)
        r = reward(kind, d_px, self.prev_d_px, landed, c.image_w_px / 2, change)
        self.prev_d_px = d_px
        self._obs = obs
        terminated = outcome is not None
        truncated = not terminated and self.steps >= c.max_steps
        info = self._info(detection, outcome)
        return obs, float(r), terminated, truncated, info

    def action_for(self, velocity: HorizontalVelocity) -> NDArray[np.float32]:
        """The action that makes this step command ``velocity`` (for Controller-driven runs)."""
        return self.scaling.to_action(velocity, self.builder.last_action)

    # -- helpers ---------------------------------------------------------------------------------
    def _advance(self, cmd_ned: NDArray[np.float64]) -> None:
        """One control period; the command takes effect ``latency_s`` after it was issued."""
        assert self.world is not None
        c, w = self.config, self.world
        self._commands.append((w.t_s, cmd_ned))
        frames = c.frames_per_step
        per_frame = max(1, math.ceil(c.control_period_s / frames / c.max_substep_s - 1e-9))
        dt = c.control_period_s / (frames * per_frame)
        for frame in range(frames):
            for _ in range(per_frame):
                due = w.t_s - self.latency_s + 1e-9
                while len(self._commands) > 1 and self._commands[1][0] <= due:
                    self._commands.pop(0)
                w.step(dt, self._commands[0][1], None, True)
                self._poses.append(self.vehicle_pose())
                if w.contact != Contact.AIR:
                    return
            if c.mode == "pixels" and frame < frames - 1:
                self._detect_frame()  # the detector sees every frame; the step uses the newest

    def truth(self) -> GroundTruth:
        """The camera's ground truth now (computed once per world instant: the detection and
        the reward of a step both ask for it)."""
        w = self.world
        assert w is not None
        cached = self._truth
        if cached is not None and cached[0] is w and cached[1] == w.t_s:
            return cached[2]
        truth = ground_truth(self.camera, w.params.boat, frame_inputs(w))
        self._truth = (w, w.t_s, truth)
        return truth

    def vehicle_pose(self) -> PoseSample:
        """The vehicle's state now, as the app's telemetry has it (NED, m, m/s, degrees)."""
        assert self.world is not None
        v = self.world.vehicle
        n, e, d = (float(x) for x in v.pos_m)
        vn, ve, vd = (float(x) for x in v.vel_m_s)
        roll, pitch, yaw = (math.degrees(float(a)) for a in (v.roll_rad, v.pitch_rad, v.yaw_rad))
        return PoseSample(self.world.t_s, n, e, d, vn, ve, vd, roll, pitch, yaw)

    def _detect_frame(self) -> Detection | None:
        """``_detect`` on the frame of this instant, remembered with its capture time."""
        assert self.world is not None
        detection = self._detect()
        self._detections.append((self.world.t_s, detection))
        return detection

    def _detect(self) -> Detection | None:
        c, w = self.config, self.world
        assert w is not None
        if c.mode == "pixels":
            return self._detector.detect(self._renderer.render(frame_inputs(w)))
        t = self.truth()
        vis = t.visible_fraction if t.in_front else 0.0
        args = (t.dx_px, t.dy_px, vis, t.height_above_deck_m, c.image_w_px, c.image_h_px)
        seen = self._errors.simulate(*args, self.np_random, t_s=w.t_s)
        if seen is None:
            return None
        return Detection(seen[0], seen[1], 0.0, 1.0, c.image_w_px, c.image_h_px)

    def height_m(self) -> float:
        """What a downward rangefinder reads: height above the surface below (m)."""
        assert self.world is not None
        return self.world.height_above_surface_m()

    def _d_px(self, obs: NDArray[np.float32]) -> float:
        return float(math.hypot(obs[0], obs[1]) * self.config.image_w_px / 2)

    def _last_obs(self) -> NDArray[np.float32]:
        return self._obs

    def _info(self, detection: Detection | None, outcome: str | None) -> dict[str, Any]:
        assert self.world is not None
        w = self.world
        info: dict[str, Any] = {
            "detection": detection,
            "height_m": self.height_m(),
            "t_s": w.t_s,
            "outcome": outcome,
            "is_success": outcome == "deck",
            "mean_speed_m_s": self.speed_sum / max(self.steps, 1),
            "pose": self.vehicle_pose(),
            "poses": list(self._poses),
            "detections": list(self._detections),
        }
        if outcome is not None and outcome.startswith(("deck", "touchdown")):
            info["touchdown_error_m"] = w.touchdowns[-1].error_m
        return info
