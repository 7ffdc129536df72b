"""The baseline: a P(D)-controller on the same observation and action as the learned actor.

It is what most users would try first, and the bar the learned policy must clear. It reads the
boat's offset from the shared :class:`ObservationBuilder` (so it sees exactly what the actor sees,
dropouts bridged the same way), turns it into metres with the height, and commands

    v = kp · offset_m + kd · d(offset_m)/dt

clipped per axis by the same :class:`ActionScaling` as the actor. The gains in ``configs/`` were
tuned in the fast environment (``flightapp.policy.evaluation.tune_baseline``, see
docs/EVALUATION.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flightapp.defaults import CAMERA_HEIGHT_PX, CAMERA_HFOV_DEG, CAMERA_WIDTH_PX, CONTROL_PERIOD_S
from flightapp.policy.interface import HorizontalVelocity
from flightapp.policy.observation import ActionScaling, ObservationBuilder, get_layout
from flightapp.vision.detection import Detection


@dataclass(frozen=True)
class PGains:
    """Gains of the baseline controller."""

    kp_per_s: float = 0.5
    """Horizontal speed per metre of offset (m/s per m); the mission config's p_gain_per_s."""
    kd: float = 0.0
    """Speed per metre/second of offset change (a damping term; 0 = pure P)."""
    use_height: bool = True
    """Offset in metres = tan-angle × height. False (or no height): as if at ``ref_height_m``, i.e.
    a plain P on the pixel offset (its gain in metres grows as the vehicle descends)."""
    ref_height_m: float = 10.0
    min_height_m: float = 0.5
    """Heights below this count as this (a rangefinder near its minimum range)."""

    def __post_init__(self) -> None:
        for name in ("kp_per_s", "kd", "ref_height_m", "min_height_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"PGains.{name}: {v!r} must be finite and >= 0")


class PController:
    """``Controller`` implementation; see the module docstring."""

    def __init__(
        self,
        gains: PGains,
        scaling: ActionScaling,
        image_w_px: int = CAMERA_WIDTH_PX,
        image_h_px: int = CAMERA_HEIGHT_PX,
        hfov_deg: float = CAMERA_HFOV_DEG,
        period_s: float = CONTROL_PERIOD_S,
        max_missed: int = 0,
        blind_below_m: float = 0.0,
    ) -> None:
        self.name = f"p-controller kp={gains.kp_per_s:g} kd={gains.kd:g}"
        self.gains, self.scaling, self.period_s = gains, scaling, period_s
        # Half the image width over the focal length: dx_n × this = tan(angle off the axis).
        self._tan_half = math.tan(math.radians(hfov_deg) / 2)
        self.builder = ObservationBuilder(
            get_layout("v1"), image_w_px, image_h_px, max_missed, blind_below_m
        )
        self._prev_m: tuple[float, float] | None = None

    def reset(self) -> None:
        self.builder.reset()
        self._prev_m = None

    def act(self, detection: Detection | None, height_m: float | None) -> HorizontalVelocity:
        obs = self.builder.observe(detection, height_m)
        if obs is None:  # lost: stop (the mission decides what comes next)
            self.builder.record_action(np.zeros(2))
            self._prev_m = None
            return HorizontalVelocity(0.0, 0.0)
        if not self.builder.fresh:  # a dropout: hold the last command
            return self.scaling.to_velocity(self.builder.held_action())
        g = self.gains
        h = g.ref_height_m if (height_m is None or not g.use_height) else height_m
        h = max(h, g.min_height_m)
        # Image right = body right; image down = behind the vehicle.
        fwd_m = -float(obs[1]) * self._tan_half * h
        right_m = float(obs[0]) * self._tan_half * h
        v_fwd, v_right = g.kp_per_s * fwd_m, g.kp_per_s * right_m
        if self._prev_m is not None and g.kd > 0:
            v_fwd += g.kd * (fwd_m - self._prev_m[0]) / self.period_s
            v_right += g.kd * (right_m - self._prev_m[1]) / self.period_s
        self._prev_m = (fwd_m, right_m)
        last = self.builder.last_action
        action = self.scaling.to_action(HorizontalVelocity(v_fwd, v_right), last)
        command = self.scaling.command(action, last)  # rate-limited like the actor's
        self.builder.record_action(command)
        return self.scaling.to_velocity(command)
