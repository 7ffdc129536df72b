"""The one interface the mission flies through: the learned actor and the baseline P-controller
both implement ``Controller``, so either can be selected in the config."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

from flightapp.vision.detection import Detection


@dataclass(frozen=True)
class HorizontalVelocity:
    """A horizontal velocity in the body's level frame (forward = the nose, right = starboard).
    The descent rate is the mission's, not the controller's (the paper: constant vz)."""

    forward_m_s: float
    right_m_s: float


class Controller(Protocol):
    name: str
    """For logs: "ddpg-actor v1", "p-controller", ..."""

    def reset(self) -> None:
        """Forget history (last action, integrators): a new attempt begins."""

    def act(self, detection: Detection | None, height_m: float | None) -> HorizontalVelocity:
        """The command for this tick; ``detection`` None means the boat is not seen."""
