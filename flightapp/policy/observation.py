"""The ONE observation builder and the ONE action scaling: training, evaluation and flight.

Nothing else in flightapp turns a detection into the actor's input or the actor's output into a
velocity: the Gymnasium environment, the evaluation protocol, the ONNX actor and the P-controller
all go through :class:`ObservationBuilder` and :class:`ActionScaling`. An exported model records
the layout version, its field names and the action scale in its metadata, and the runtime refuses a
model whose layout it does not build (see ``actor.py``).

Layouts (all values float32, offsets normalised by *half the image width* on both axes, so a
pixel is the same size on both axes; with the default 90° camera that is the tangent of the angle
off the optical axis)::

    v1  (the paper's 4 values)  [dx_n, dy_n, last_forward, last_right]
    v2  (v1 + height)           [dx_n, dy_n, last_forward, last_right, height_n]
    v3  (the estimator's state) [rel_fwd_n, rel_right_n, rel_vfwd_n, rel_vright_n, deck_vfwd_n,
                                 deck_vright_n, height_n, sigma_n, tracking, last_forward,
                                 last_right]

- ``dx_n = dx_px / (W/2)`` (+ right), ``dy_n = dy_px / (W/2)`` (+ down: the boat is *behind*);
  in view, ``dx_n`` is in [-1, 1] and ``dy_n`` in [-H/W, H/W].
- ``last_forward``, ``last_right``: the previous action in [-1, 1] (0 after ``reset``). With it a
  memoryless network can act as an integrator: it can hold a velocity to follow a moving boat.
- ``height_n = height_m / 10`` clipped to [0, 3] (height above what is below, as a rangefinder
  reads it; 0 when unknown).

v3 is built by :func:`estimate_observation` from the landing-target estimate
(``flightapp.estimation.TargetEstimate``) and the vehicle's pose, not from a detection: it is the
input of a *residual* actor that adds a correction to the tracking controller's command
(``flightapp.policy.residual``). All in the level body frame (forward = the nose, right =
starboard), so the actor does not depend on the heading: ``rel_*`` is the deck centre minus the
vehicle (position predicted to the pose's time, / ``POS_SCALE_M``; velocity / ``VEL_SCALE_M_S``),
``deck_v*`` the deck's own velocity (/ ``VEL_SCALE_M_S``), ``height_n`` as v2 (above the deck),
``sigma_n`` the position's 1-sigma (/ ``SIGMA_SCALE_M``), ``tracking`` 1 with a usable estimate
(0: none or lost, every other field but the height 0), ``last_*`` the previous residual action in
[-1, 1]. Each is clipped to its bound.

Actions are in [-1, 1]²: ``[forward, right]`` in the level body frame. They become a *command*
in [-1, 1]² (the normalised velocity, which the next observation carries as ``last_*``), scaled by
``ActionScaling.max_speed_m_s`` to m/s (the paper: ±0.25 m/s). Two modes:

- absolute (``max_delta`` 0, the paper): command = action;
- incremental (``max_delta`` > 0, a deviation behind config): command = clip(last command +
  max_delta · action), i.e. the action changes the velocity by at most ``max_delta`` of the
  full scale per step: smooth commands (the body-fixed camera stays nearly level) and an
  integrator by construction (a moving boat is followed with no steady-state lag).

The exported ONNX model contains both the mode and the scale, so it outputs m/s;
``ActionScaling.to_action`` turns a velocity back into the action that would give it.

Short detector dropouts: a missing detection is bridged by holding the last offsets for up to
``max_missed`` consecutive steps; after that the target is *lost* (``observe`` returns None).
Below ``blind_below_m`` (the final approach: the boat fills the image and the detector misses
most frames) misses never make the target lost; the last offsets are held down to the deck, as
ArduPilot's ``PLND_ALT_MIN`` keeps landing when the target is lost below it. On a held
observation (``fresh`` False) every controller repeats its last command instead of acting on stale
offsets (a zero-order hold): the environment does the same, so training and flight agree.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from flightapp.estimation.pose_buffer import PoseSample
from flightapp.estimation.target_filter import TargetEstimate
from flightapp.policy.interface import HorizontalVelocity
from flightapp.vision.detection import Detection

Obs = NDArray[np.float32]

HEIGHT_SCALE_M = 10.0
"""height_n = height / 10 m: the search altitude maps to about 1."""
HEIGHT_MAX_N = 3.0
POS_SCALE_M = 5.0
"""v3: rel_fwd_n = metres / 5, clipped to ±3 (15 m: the image at 10 m is ±10 m wide)."""
VEL_SCALE_M_S = 3.0
"""v3: velocities / 3 m/s, clipped to ±3 (9 m/s)."""
SIGMA_SCALE_M = 1.0
"""v3: sigma_n = the estimate's position 1-sigma in metres, clipped to [0, 3]."""
V3_SIGNED = (
    "rel_fwd_n",
    "rel_right_n",
    "rel_vfwd_n",
    "rel_vright_n",
    "deck_vfwd_n",
    "deck_vright_n",
)


@dataclass(frozen=True)
class ObservationLayout:
    """A versioned observation layout: what each input of the actor means."""

    version: str
    fields: tuple[str, ...]

    @property
    def dim(self) -> int:
        return len(self.fields)

    def bounds(self, image_w_px: int, image_h_px: int) -> tuple[Obs, Obs]:
        """Lower and upper bound of every field (for the Gymnasium observation space)."""
        ymax = image_h_px / image_w_px
        hi = {"dx_n": 1.0, "dy_n": ymax, "last_forward": 1.0, "last_right": 1.0}
        lo = {k: -v for k, v in hi.items()}
        hi["height_n"], lo["height_n"] = HEIGHT_MAX_N, 0.0
        for f in V3_SIGNED:
            hi[f], lo[f] = 3.0, -3.0
        hi["sigma_n"], lo["sigma_n"] = 3.0, 0.0
        hi["tracking"], lo["tracking"] = 1.0, 0.0
        return (
            np.array([lo[f] for f in self.fields], np.float32),
            np.array([hi[f] for f in self.fields], np.float32),
        )


LAYOUTS: dict[str, ObservationLayout] = {
    "v1": ObservationLayout("v1", ("dx_n", "dy_n", "last_forward", "last_right")),
    "v2": ObservationLayout("v2", ("dx_n", "dy_n", "last_forward", "last_right", "height_n")),
    "v3": ObservationLayout(
        "v3",
        (*V3_SIGNED, "height_n", "sigma_n", "tracking", "last_forward", "last_right"),
    ),
}
"""Every layout this runtime can build, by version. Never change one: add a new version."""


def get_layout(version: str) -> ObservationLayout:
    try:
        return LAYOUTS[version]
    except KeyError:
        raise ValueError(
            f"unknown observation layout {version!r}; this runtime builds {sorted(LAYOUTS)}"
        ) from None


@dataclass(frozen=True)
class ActionScaling:
    """Actions in [-1, 1]² ↔ horizontal velocity (forward, right) in m/s."""

    max_speed_m_s: float = 0.25
    """Speed per axis at command ±1 (the paper: 0.25 m/s)."""
    max_delta: float = 0.0
    """0: absolute actions (the paper). > 0: incremental, the command changes by at most this
    (a fraction of the full scale) per step."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.max_speed_m_s) and self.max_speed_m_s > 0):
            raise ValueError(f"ActionScaling.max_speed_m_s: {self.max_speed_m_s!r} must be > 0")
        if not (math.isfinite(self.max_delta) and 0 <= self.max_delta <= 2):
            raise ValueError(f"ActionScaling.max_delta: {self.max_delta!r} must be in [0, 2]")

    def command(
        self, action: NDArray[np.floating], last_command: NDArray[np.floating]
    ) -> NDArray[np.float32]:
        """The normalised velocity command an action gives after ``last_command``."""
        a = np.clip(np.asarray(action, np.float64).reshape(2), -1.0, 1.0)
        if self.max_delta > 0:
            a = np.asarray(last_command, np.float64).reshape(2) + self.max_delta * a
        return np.clip(a, -1.0, 1.0).astype(np.float32)

    def to_velocity(
        self, command: NDArray[np.floating] | tuple[float, float]
    ) -> HorizontalVelocity:
        c = np.clip(np.asarray(command, dtype=np.float64).reshape(2), -1.0, 1.0)
        return HorizontalVelocity(
            float(c[0] * self.max_speed_m_s), float(c[1] * self.max_speed_m_s)
        )

    def to_command(self, velocity: HorizontalVelocity) -> NDArray[np.float32]:
        c = np.array([velocity.forward_m_s, velocity.right_m_s]) / self.max_speed_m_s
        return np.clip(c, -1.0, 1.0).astype(np.float32)

    def to_action(
        self, velocity: HorizontalVelocity, last_command: NDArray[np.floating] | None = None
    ) -> NDArray[np.float32]:
        """The action that commands ``velocity`` (as near as one step allows)."""
        c = self.to_command(velocity)
        if self.max_delta > 0:
            if last_command is None:
                raise ValueError("incremental actions need the last command")
            c = (c - np.asarray(last_command, np.float32).reshape(2)) / self.max_delta
        return np.clip(c, -1.0, 1.0).astype(np.float32)


class ObservationBuilder:
    """Builds the actor's input from the detector's output, step by step (stateful: it keeps the
    last action and the last seen offsets). One instance per flight or episode; ``reset`` between
    attempts."""

    def __init__(
        self,
        layout: ObservationLayout,
        image_w_px: int,
        image_h_px: int,
        max_missed: int = 0,
        blind_below_m: float = 0.0,
    ) -> None:
        if image_w_px <= 0 or image_h_px <= 0:
            raise ValueError(f"image size must be positive, got {image_w_px}x{image_h_px}")
        if max_missed < 0:
            raise ValueError(f"max_missed must be >= 0, got {max_missed}")
        self.layout = layout
        self.image_w_px, self.image_h_px = image_w_px, image_h_px
        self.max_missed = max_missed
        self.blind_below_m = blind_below_m
        self.low, self.high = layout.bounds(image_w_px, image_h_px)
        self.reset()

    def reset(self) -> None:
        self.last_action = np.zeros(2, np.float32)
        self.last_offset_n: tuple[float, float] | None = None
        self.missed = 0
        self.fresh = False
        """Whether the last ``observe`` had a new detection (False: offsets held)."""

    def observe(self, detection: Detection | None, height_m: float | None) -> Obs | None:
        """The observation for this step, or None when the target is lost (no detection for more
        than ``max_missed`` steps in a row, or none yet)."""
        if detection is None:
            blind = height_m is not None and height_m < self.blind_below_m
            self.missed += 0 if blind else 1
            self.fresh = False
            if self.last_offset_n is None or self.missed > self.max_missed:
                return None
        else:
            if (detection.image_w_px, detection.image_h_px) != (self.image_w_px, self.image_h_px):
                raise ValueError(
                    f"detection from a {detection.image_w_px}x{detection.image_h_px} image, but "
                    f"the observation is built for {self.image_w_px}x{self.image_h_px}"
                )
            half_w = self.image_w_px / 2
            self.last_offset_n = (detection.dx_px / half_w, detection.dy_px / half_w)
            self.missed = 0
            self.fresh = True
        dx_n, dy_n = self.last_offset_n
        values = {
            "dx_n": dx_n,
            "dy_n": dy_n,
            "last_forward": float(self.last_action[0]),
            "last_right": float(self.last_action[1]),
            "height_n": 0.0 if height_m is None else height_m / HEIGHT_SCALE_M,
        }
        obs = np.array([values[f] for f in self.layout.fields], np.float32)
        return np.clip(obs, self.low, self.high)

    def held_action(self) -> NDArray[np.float32]:
        """The command to repeat while the observation is held (see the module docstring)."""
        return self.last_action.copy()

    def record_action(self, action: NDArray[np.floating]) -> None:
        """Remember the command actually applied (in [-1, 1]); the next observation carries it."""
        self.last_action = np.clip(np.asarray(action, np.float32).reshape(2), -1.0, 1.0)


_V3_BOUNDS = LAYOUTS["v3"].bounds(1, 1)
"""v3's bounds do not depend on the image size (no pixel field): built once, not every tick."""


def level_body(north: float, east: float, yaw_deg: float) -> tuple[float, float]:
    """A horizontal NED vector in the level body frame: (forward, right)."""
    y = math.radians(yaw_deg)
    cy, sy = math.cos(y), math.sin(y)
    return cy * north + sy * east, -sy * north + cy * east


def level_body_to_ned(forward: float, right: float, yaw_deg: float) -> tuple[float, float]:
    """The inverse of :func:`level_body`: (north, east)."""
    y = math.radians(yaw_deg)
    cy, sy = math.cos(y), math.sin(y)
    return cy * forward - sy * right, sy * forward + cy * right


def estimate_observation(
    estimate: TargetEstimate | None,
    vehicle: PoseSample,
    height_m: float | None,
    last_action: NDArray[np.floating],
) -> Obs:
    """The v3 observation (module docstring): the estimate predicted to the vehicle's time, in
    the level body frame, normalised and clipped. The one builder of v3, in training and flight."""
    layout = LAYOUTS["v3"]
    lo, hi = _V3_BOUNDS
    values = dict.fromkeys(layout.fields, 0.0)
    last = np.clip(np.asarray(last_action, np.float64).reshape(2), -1.0, 1.0)
    values["last_forward"], values["last_right"] = float(last[0]), float(last[1])
    if height_m is not None and math.isfinite(height_m):
        values["height_n"] = height_m / HEIGHT_SCALE_M
    if estimate is not None and not estimate.lost:
        dt = vehicle.t_s - estimate.t_s
        rel_n = estimate.north_m + estimate.vn_m_s * dt - vehicle.north_m
        rel_e = estimate.east_m + estimate.ve_m_s * dt - vehicle.east_m
        yaw = vehicle.yaw_deg
        rf, rr = level_body(rel_n, rel_e, yaw)
        vf, vr = level_body(estimate.vn_m_s - vehicle.vn_m_s, estimate.ve_m_s - vehicle.ve_m_s, yaw)
        df, dr = level_body(estimate.vn_m_s, estimate.ve_m_s, yaw)
        values.update(
            rel_fwd_n=rf / POS_SCALE_M,
            rel_right_n=rr / POS_SCALE_M,
            rel_vfwd_n=vf / VEL_SCALE_M_S,
            rel_vright_n=vr / VEL_SCALE_M_S,
            deck_vfwd_n=df / VEL_SCALE_M_S,
            deck_vright_n=dr / VEL_SCALE_M_S,
            sigma_n=estimate.position_sigma_m / SIGMA_SCALE_M,
            tracking=1.0,
        )
    obs = np.array([values[f] for f in layout.fields], np.float32)
    return np.clip(obs, lo, hi)
