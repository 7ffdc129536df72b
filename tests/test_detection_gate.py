"""The control loop's jump gate (flightapp/detection_gate.py): a detection is judged with the
pose the vehicle had when its frame was captured, not the pose at the tick that judges it."""

from __future__ import annotations

from typing import Any

import pytest

from flightapp.detection_gate import DetectionGate
from flightapp.telemetry import Attitude, PositionNed, Stamped, TelemetryCache
from flightapp.vision.detection import Detection


def centred() -> Detection:
    return Detection(0.0, 0.0, 1000.0, 0.9, 640, 480)


def at(cache: TelemetryCache, t_s: float, roll_deg: float) -> None:
    """The vehicle hovering 1 m over the deck at the origin, rolled ``roll_deg``."""
    cache.position = Stamped(PositionNed(0.0, 0.0, -1.0, 0.0, 0.0, 0.0), t_s)
    cache.attitude = Stamped(Attitude(roll_deg, 0.0, 0.0), t_s)


def test_a_roll_after_the_capture_does_not_move_the_deck() -> None:
    """The frame was captured level with the deck below it; by the tick the vehicle had rolled
    20 degrees (a gust). Judged with the tick's attitude, the same image would put the deck
    0.36 m aside at 1 m and be rejected; with the capture's, it has not moved."""
    events: list[tuple[str, dict[str, Any]]] = []
    gate = DetectionGate(0.3, 90.0, lambda kind, **f: events.append((kind, f)))
    cache = TelemetryCache()
    at(cache, 0.00, 0.0)
    gate.observe(cache)
    assert gate.admitted(centred(), 1, 0.0, 1.0, over_deck=True)
    at(cache, 0.10, 0.0)
    gate.observe(cache)
    at(cache, 0.16, 20.0)
    gate.observe(cache)
    tilted = gate.pose_at(0.16)
    assert tilted is not None and tilted.roll_deg == pytest.approx(20.0)
    assert gate.admitted(centred(), 2, 0.10, 1.0, over_deck=True)
    assert events == []
    # The same frame stamped at the tick (the old way) is a 0.36 m jump: rejected, logged once.
    assert not gate.admitted(centred(), 3, 0.16, 1.0, over_deck=True)
    assert not gate.admitted(centred(), 3, 0.16, 1.0, over_deck=True)
    assert [k for k, _ in events] == ["detection_rejected"]
    assert events[0][1]["seq"] == 3 and events[0][1]["jump_m"] == pytest.approx(0.36, abs=0.01)


def test_the_pose_between_samples_is_interpolated_and_none_where_unknown() -> None:
    gate = DetectionGate(0.3, 90.0, lambda kind, **f: None)
    cache = TelemetryCache()
    assert gate.pose_at(0.0) is None  # nothing yet
    gate.observe(cache)  # no position, no attitude: nothing kept
    assert gate.pose_at(0.0) is None
    at(cache, 1.0, 0.0)
    gate.observe(cache)
    at(cache, 1.1, 10.0)
    gate.observe(cache)
    mid = gate.pose_at(1.05)
    assert mid is not None and mid.roll_deg == pytest.approx(5.0)
    assert gate.pose_at(None) is None
    assert gate.pose_at(0.5) is None, "long before the history: the level model"
    late = gate.pose_at(1.18)  # one 20 Hz position packet late or lost
    assert late is not None and late.roll_deg == pytest.approx(10.0)
    assert gate.pose_at(1.25) is None
    at(cache, 2.0, 0.0)  # a telemetry gap of 0.9 s
    gate.observe(cache)
    assert gate.pose_at(1.5) is None
