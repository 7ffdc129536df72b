"""Landing-target estimation: where the deck is and how it moves, from detections and the pose.

Pure, synchronous code with injected times (no asyncio, no clock reads, no simulator): a
:class:`PoseBuffer` of the vehicle's recent states, :func:`deck_measurement` from one detection to
a deck position in local NED with its covariance, and :class:`TargetFilter`, a constant-velocity
Kalman filter of the deck. See docs/ESTIMATION.md.
"""

from flightapp.estimation.measurement import (
    CameraGeometry,
    DeckMeasurement,
    MeasurementNoise,
    deck_measurement,
    measurement_from_detection,
)
from flightapp.estimation.pose_buffer import PoseBuffer, PoseSample
from flightapp.estimation.target_filter import (
    FilterParams,
    TargetEstimate,
    TargetFilter,
    UpdateResult,
    UpdateStatus,
)

__all__ = [
    "CameraGeometry",
    "DeckMeasurement",
    "FilterParams",
    "MeasurementNoise",
    "PoseBuffer",
    "PoseSample",
    "TargetEstimate",
    "TargetFilter",
    "UpdateResult",
    "UpdateStatus",
    "deck_measurement",
    "measurement_from_detection",
]
