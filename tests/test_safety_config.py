"""SafetyConfig: the defaults the design names, and errors that name the field, the value and
what was expected."""

from __future__ import annotations

import dataclasses
import math

import pytest

from flightapp.safety.config import SafetyConfig, SafetyConfigError
from flightapp.safety.types import SafetyAction


def test_the_defaults_are_the_designed_ones() -> None:
    c = SafetyConfig()
    assert (c.fence_radius_m, c.fence_min_alt_m, c.fence_max_alt_m) == (30.0, 1.0, 40.0)
    assert (c.max_attempts, c.lost_timeout_s, c.max_frame_age_s) == (10, 1.0, 0.3)
    assert (c.camera_timeout_s, c.setpoint_timeout_s) == (2.0, 0.3)
    assert (c.battery_warn_frac, c.battery_critical_frac) == (0.30, 0.15)
    assert (c.decel_m_s2, c.latency_s, c.search_altitude_m) == (2.0, 0.2, 10.0)
    assert c.final_descent_height_m == 0.6
    assert c.fence_action is SafetyAction.RETURN and c.shutdown_action is SafetyAction.RETURN


def _number_fields() -> list[str]:
    return [
        f.name
        for f in dataclasses.fields(SafetyConfig)
        if f.metadata["check"] in ("positive", "non_negative", "fraction", "optional_positive")
    ]


@pytest.mark.parametrize("name", _number_fields())
@pytest.mark.parametrize("bad", [math.nan, math.inf, -1.0, "1.0"])
def test_every_number_rejects_nan_inf_negative_and_strings(name: str, bad: object) -> None:
    with pytest.raises(SafetyConfigError) as err:
        SafetyConfig(**{name: bad})  # type: ignore[arg-type]
    assert err.value.field == name
    assert name in str(err.value) and repr(bad) in str(err.value)
    assert "expected" in str(err.value)


@pytest.mark.parametrize("bad", [0, -3, 2.5, True, "10"])
def test_max_attempts_must_be_a_whole_number_of_at_least_one(bad: object) -> None:
    with pytest.raises(SafetyConfigError, match=r"max_attempts = .*expected a whole number >= 1"):
        SafetyConfig(max_attempts=bad)  # type: ignore[arg-type]


def test_a_fence_action_that_would_land_on_the_water_is_refused() -> None:
    with pytest.raises(SafetyConfigError, match=r"fence_action .*HOLD or SafetyAction\.RETURN"):
        SafetyConfig(fence_action=SafetyAction.LAND)
    with pytest.raises(SafetyConfigError, match="shutdown_action"):
        SafetyConfig(shutdown_action="return")  # type: ignore[arg-type]
    assert (
        SafetyConfig(estimator_action=SafetyAction.RETURN).estimator_action is SafetyAction.RETURN
    )


@pytest.mark.parametrize(
    ("overrides", "field", "expected"),
    [
        ({"battery_critical_frac": 0.35}, "battery_critical_frac", "< battery_warn_frac"),
        ({"battery_warn_v": 14.0, "battery_critical_v": 14.5}, "battery_critical_v", "< battery_"),
        ({"fence_min_alt_m": 45.0}, "fence_max_alt_m", "> fence_min_alt_m"),
        ({"search_altitude_m": 39.5}, "search_altitude_m", "inside the fence"),
        ({"final_descent_height_m": 12.0}, "final_descent_height_m", "< search_altitude_m"),
        ({"max_frame_age_s": 1.5}, "max_frame_age_s", "< lost_timeout_s"),
        ({"climb_speed_m_s": 3.0}, "climb_speed_m_s", "<= max_climb_speed_m_s"),
        ({"link_lost_s": 0.4}, "link_lost_s", "> telemetry_timeout_s"),
        ({"heartbeat_timeout_s": 0.9}, "heartbeat_timeout_s", "heartbeats come at 1 Hz"),
        ({"setpoint_timeout_s": 0.02}, "setpoint_timeout_s", "one 20 Hz control tick"),
        ({"fence_margin_m": 20.0}, "fence_margin_m", "half of fence_radius_m"),
        ({"descent_cone_frac": 1.0}, "descent_cone_frac", "between 0 and 1"),
    ],
)
def test_incoherent_values_name_the_field_and_what_it_must_relate_to(
    overrides: dict[str, float], field: str, expected: str
) -> None:
    with pytest.raises(SafetyConfigError) as err:
        SafetyConfig(**overrides)  # type: ignore[arg-type]
    assert err.value.field == field
    assert expected in str(err.value)


def test_voltage_thresholds_are_optional() -> None:
    assert SafetyConfig(battery_warn_v=14.4).battery_critical_v is None
