"""The mission's phases, outcomes and result record (``mission`` re-exports them)."""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import Any

from flightapp.safety.types import Phase as SafetyPhase


class Phase(enum.StrEnum):
    PREFLIGHT = "preflight"
    ARM = "arm"
    TAKEOFF = "takeoff"
    ACQUIRE = "acquire"
    TRACK = "track"
    TOUCHDOWN = "touchdown"
    DISARMED = "disarmed"
    ABORTED = "aborted"


SAFETY_PHASE = {
    Phase.PREFLIGHT: SafetyPhase.GROUND,
    Phase.ARM: SafetyPhase.GROUND,
    Phase.TAKEOFF: SafetyPhase.TAKEOFF,
    Phase.ACQUIRE: SafetyPhase.ACQUIRE,
    Phase.TRACK: SafetyPhase.DESCEND,
    Phase.TOUCHDOWN: SafetyPhase.TOUCHDOWN,
    Phase.DISARMED: SafetyPhase.GROUND,
    Phase.ABORTED: SafetyPhase.GROUND,
}
"""The supervisor's view of where the mission is (which of its rules apply)."""


class Outcome(enum.StrEnum):
    LANDED = "landed"
    ABORTED = "aborted_safe"
    REFUSED = "refused"
    """Preflight failed: nothing was armed."""
    ERROR = "error"


@dataclass
class MissionResult:
    outcome: Outcome
    reason: str
    attempts: int = 0
    duration_s: float = 0.0
    phases: list[str] = field(default_factory=list)
    controller: dict[str, Any] = field(default_factory=dict)
    """What steered (``app.describe_controller``): kind, name, and a model's file and sha256."""
    telemetry_conflicts: int = 0
    """Telemetry no single vehicle could send, refused or flagged (``TelemetryCache``: positions
    that jump, armed state or mode flip-flopping: two vehicles with one system id?)."""
