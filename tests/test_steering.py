"""The tracker's search around a drifting datum and its restarts (flightapp/steering.py)."""

from __future__ import annotations

import math
from typing import Any

import pytest

from flightapp.app import build_parts
from flightapp.config import load_config
from flightapp.estimation.measurement import DeckMeasurement
from flightapp.estimation.target_filter import TargetEstimate
from flightapp.frame_intake import FrameIntake
from flightapp.mission_io import TickInputs
from flightapp.policy.track import TargetTracker
from flightapp.safety.testing import healthy_snapshot
from flightapp.steering import Steering
from flightapp.telemetry import TelemetryCache

HOME = (1.0, 2.0, 0.0)
"""Where the vehicle armed, in the autopilot's local frame (the estimator's)."""


class NoCamera:
    def latest(self) -> None:
        return None


def estimate(
    north: float, east: float, vn: float, ve: float, sigma_v: float, lost: bool = True
) -> TargetEstimate:
    cov = [[0.0] * 4 for _ in range(4)]
    cov[0][0] = cov[1][1] = 0.5**2
    cov[2][2] = cov[3][3] = sigma_v**2
    rows = tuple(tuple(r) for r in cov)
    return TargetEstimate(0.0, north, east, vn, ve, rows, 1.0, None, None, 0, lost)


def steering(est: TargetEstimate | None) -> tuple[Steering, TargetTracker, Any]:
    cfg = load_config(None, {"controller.kind": "track", "mission.search_speed_m_s": 1.0})
    tracker, _, safety = build_parts(cfg)
    assert isinstance(tracker, TargetTracker)
    tracker.estimate = lambda now_s: est  # type: ignore[method-assign]
    return Steering(cfg, safety, tracker, lambda: HOME), tracker, (cfg, safety)


def fix_and_estimate(tracker: TargetTracker) -> TargetEstimate:
    """The new track's first fix, straight into the filter; its estimate then."""
    tracker.filter.update(DeckMeasurement(6.0, 30.0, 2.0, ((0.04, 0.0), (0.0, 0.04)), 0, 0, 9))
    est = tracker.filter.predict(6.0)
    assert est is not None
    return est


def propose(s: Steering, parts: Any, searching: bool) -> Any:
    cfg, safety = parts
    snap = healthy_snapshot(5.0, position_ned_m=(0.0, 0.0, -10.0))
    intake = FrameIntake(NoCamera(), None, None, lambda *a, **k: None)  # type: ignore[arg-type]
    return s.propose(TickInputs(None, snap, cfg, safety), intake, TelemetryCache(), 5.0, searching)


def test_a_lost_boat_is_searched_for_around_where_it_went_drifting_with_it() -> None:
    s, tracker, parts = steering(estimate(11.0, 2.0, 0.0, 2.0, 0.3))  # 10 m north of home
    datum = s.restart(healthy_snapshot(5.0, position_ned_m=(0.0, 0.0, -10.0)), 5.0)
    assert datum == {"ne": [10.0, 0.0], "v_ne": [0.0, 2.0]}
    sp = propose(s, parts, searching=False)  # after a loss: the mission is no longer searching
    assert sp is not None
    assert (sp.north_m_s, sp.east_m_s) == pytest.approx((1.0, 2.0)), "to the datum, plus drift"
    first = fix_and_estimate(tracker)
    assert (first.vn_m_s, first.ve_m_s) == (0.0, 2.0), "the new track starts moving"
    assert first.velocity_sigma_m_s == pytest.approx(0.5)


def test_an_uncertain_velocity_does_not_move_the_datum() -> None:
    s, tracker, parts = steering(estimate(11.0, 2.0, 0.0, 2.0, 1.5))
    datum = s.restart(healthy_snapshot(5.0, position_ned_m=(0.0, 0.0, -10.0)), 5.0)
    assert datum == {"ne": [10.0, 0.0], "v_ne": [0.0, 0.0]}
    sp = propose(s, parts, searching=False)
    assert sp is not None and (sp.north_m_s, sp.east_m_s) == pytest.approx((1.0, 0.0))
    first = fix_and_estimate(tracker)
    assert (first.vn_m_s, first.ve_m_s) == (0.0, 0.0), "the new track starts at rest"


def test_without_an_estimate_a_loss_proposes_nothing_and_a_search_starts_where_it_is() -> None:
    s, _, parts = steering(None)
    assert s.restart(healthy_snapshot(5.0), 5.0) is None
    assert propose(s, parts, searching=False) is None, "the supervisor's stop and climb"
    sp = propose(s, parts, searching=True)
    assert sp is not None and (sp.north_m_s, sp.east_m_s) == pytest.approx((1.0, 0.0))
    assert math.isfinite(sp.down_m_s)


def test_a_track_still_good_when_an_attempt_ends_is_kept_but_the_take_offs_is_not() -> None:
    s, tracker, _ = steering(estimate(11.0, 2.0, 0.0, 2.0, 0.3, lost=False))
    resets: list[int] = []
    inner = tracker.reset

    def counting_reset() -> None:
        resets.append(1)
        inner()

    tracker.reset = counting_reset  # type: ignore[method-assign]
    snap = healthy_snapshot(5.0, position_ned_m=(0.0, 0.0, -10.0))
    assert s.restart(snap, 5.0) is None and not resets, "kept: flown on"
    datum = s.restart(snap, 5.0, keep_a_good_track=False)  # the take-off watch's estimate
    assert datum == {"ne": [10.0, 0.0], "v_ne": [0.0, 2.0]} and resets == [1]
