"""The safety supervisor: pure decisions on (state, inputs, time), the last stage before the
vehicle."""

from flightapp.safety.config import SafetyConfig, SafetyConfigError
from flightapp.safety.supervisor import Supervisor, SupervisorStatus
from flightapp.safety.types import (
    Clock,
    Phase,
    Rule,
    SafetyAction,
    SafetyDecision,
    VehicleSnapshot,
    VelocitySetpoint,
)

__all__ = [
    "Clock",
    "Phase",
    "Rule",
    "SafetyAction",
    "SafetyConfig",
    "SafetyConfigError",
    "SafetyDecision",
    "Supervisor",
    "SupervisorStatus",
    "VehicleSnapshot",
    "VelocitySetpoint",
]
