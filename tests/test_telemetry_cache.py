"""The telemetry cache's height: the rangefinder, else the local position above home; never
PX4's relative altitude (docs/FACTS.md §7)."""

from __future__ import annotations

from flightapp.telemetry import PositionNed, Stamped, TelemetryCache


def cache_at(down_m: float, rel_alt_m: float, rangefinder_m: float | None) -> TelemetryCache:
    c = TelemetryCache()
    c.position = Stamped(PositionNed(0.0, 0.0, down_m, 0.0, 0.0, 0.0), 10.0)
    c.relative_alt_m = Stamped(rel_alt_m, 10.0)
    if rangefinder_m is not None:
        c.rangefinder_m = Stamped(rangefinder_m, 10.0)
    return c


def test_height_is_the_rangefinder_when_it_is_fresh() -> None:
    assert cache_at(-6.0, 4.5, 6.2).height_m(10.1, home_down_m=0.0) == 6.2


def test_without_a_rangefinder_height_comes_from_the_local_position_not_relative_altitude() -> None:
    c = cache_at(-6.0, 4.5, None)  # relative altitude 1.5 m off, as measured on PX4
    assert c.height_m(10.1, home_down_m=0.5) == 6.5


def test_a_stale_rangefinder_falls_back_and_nothing_known_is_none() -> None:
    c = cache_at(-6.0, 4.5, 6.2)
    assert c.height_m(11.0, home_down_m=0.0) is None  # everything older than 0.5 s
    assert cache_at(-6.0, 4.5, None).height_m(10.1) is None  # no home: no reference


def test_the_snapshot_takes_either_autopilots_failsafe_announcement_and_no_clearance() -> None:
    """The supervisor's ``failsafe_said_t`` comes from the newest status text that announces a
    failsafe (PX4's "Failsafe activated", ArduCopter's "<type> Failsafe"); a clearance after it
    does not hide it, and a clearance alone is none."""
    from flightapp.mission_io import snapshot_of

    cache = TelemetryCache()
    cache.status_texts.append(Stamped("WARNING: GCS Failsafe Cleared", 3.0))
    assert snapshot_of(cache, 5.0, (0.0, 0.0, 0.0)).failsafe_said_t == float("-inf")
    cache.status_texts.append(Stamped("WARNING: GCS Failsafe", 4.0))
    cache.status_texts.append(Stamped("INFO: Mode change", 4.5))
    assert snapshot_of(cache, 5.0, (0.0, 0.0, 0.0)).failsafe_said_t == 4.0
    cache.status_texts.append(Stamped("CRITICAL: Failsafe activated", 6.0))
    assert snapshot_of(cache, 7.0, (0.0, 0.0, 0.0)).failsafe_said_t == 6.0
