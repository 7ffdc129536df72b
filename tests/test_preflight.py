"""The failsafe audit and the health words, as pure functions (no vehicle, no event loop).

One rule for both autopilots (docs/FACTS.md §7): a configuration in which the death of the app
leaves the vehicle hovering for ever or coming down blind over the water is refused, naming the
parameter and the safe values; ``check --fix`` sets exactly what is refused.
"""

from __future__ import annotations

from typing import Any

import pytest

from flightapp import preflight
from flightapp.telemetry import Health, PositionNed, Stamped, TelemetryCache

APP_ID = 1
"""The app's own system id (``vehicle.system_id``'s default)."""
ARDUPILOT_SAFE: dict[str, float | int | None] = {
    "FS_GCS_ENABLE": 1,
    "MAV_GCS_SYSID": APP_ID,
    "FS_OPTIONS": 8,
    "GUID_TIMEOUT": 3.0,
    "RTL_ALT": 1500,
    "PLND_ENABLED": 0,
}
"""ArduCopter as ``check --fix`` leaves it (plus FS_OPTIONS' continue-landing bit)."""
ARDUPILOT_DEFAULTS: dict[str, float | int | None] = {
    **ARDUPILOT_SAFE,
    "FS_GCS_ENABLE": 0,
    "MAV_GCS_SYSID": 255,
    "FS_OPTIONS": 0,
}
"""ArduCopter's defaults (measured: FS_GCS_ENABLE 0, MAV_GCS_SYSID 255, GUID_TIMEOUT 3 s)."""


def audit(params: dict[str, Any], app_id: int | None = APP_ID) -> preflight.Audit:
    return preflight.failsafe_audit("ardupilot", params, app_id)


# -- PX4 -----------------------------------------------------------------------------------------
@pytest.mark.parametrize("value", [0, 1, 2, 6, 7])
def test_px4_offboard_loss_actions_that_come_down_blind_or_drop_are_refused(value: int) -> None:
    params = {"COM_OBL_RC_ACT": value, "NAV_DLL_ACT": 2, "COM_OF_LOSS_T": 1.0}
    result = preflight.failsafe_audit("px4", params)
    assert not result.ok
    assert result.refusals[0].startswith(f"COM_OBL_RC_ACT = {value} (")
    assert "3 (Return), 4 (Land), 5 (Hold)" in result.refusals[0]
    assert preflight.recommended_fixes("px4", params) == {"COM_OBL_RC_ACT": 5}


@pytest.mark.parametrize("value", [3, 4, 5])
def test_px4_offboard_loss_actions_that_keep_the_position_pass(value: int) -> None:
    params = {"COM_OBL_RC_ACT": value, "NAV_DLL_ACT": 2, "COM_OF_LOSS_T": 1.0}
    result = preflight.failsafe_audit("px4", params)
    assert result.ok and result.warnings == []
    assert preflight.recommended_fixes("px4", params) == {}


def test_px4_a_datalink_loss_that_drops_is_refused_and_doing_nothing_is_a_warning() -> None:
    dropped = preflight.failsafe_audit("px4", {"COM_OBL_RC_ACT": 5, "NAV_DLL_ACT": 6})
    assert not dropped.ok and "NAV_DLL_ACT = 6 (Disarm)" in dropped.refusals[0]
    nothing = preflight.failsafe_audit("px4", {"COM_OBL_RC_ACT": 5, "NAV_DLL_ACT": 0})
    assert nothing.ok and nothing.warnings == [
        "NAV_DLL_ACT = 0: the autopilot does nothing on data-link loss"
    ]


def test_an_unreadable_parameter_is_a_warning_not_a_pass_or_a_refusal() -> None:
    result = preflight.failsafe_audit("px4", {"COM_OBL_RC_ACT": None, "NAV_DLL_ACT": 2})
    assert result.ok and result.warnings == ["COM_OBL_RC_ACT could not be read"]


# -- ArduPilot -----------------------------------------------------------------------------------
def test_ardupilot_as_check_fix_leaves_it_passes_without_a_word() -> None:
    result = audit(ARDUPILOT_SAFE)
    assert result.ok and result.warnings == []
    assert preflight.recommended_fixes("ardupilot", ARDUPILOT_SAFE, APP_ID) == {}


def test_ardupilots_defaults_are_refused_twice_and_fix_sets_both() -> None:
    """FS_GCS_ENABLE 0 is PX4's COM_OBL_RC_ACT 0 here: the app dies, the copter hovers in GUIDED
    for ever; and with MAV_GCS_SYSID 255 the failsafe would never hear the app (id 1) anyway."""
    result = audit(ARDUPILOT_DEFAULTS)
    assert not result.ok and len(result.refusals) == 2
    gcs, sysid = result.refusals
    assert gcs.startswith("FS_GCS_ENABLE = 0 (Disabled: ")
    assert "hovers in GUIDED for ever" in gcs
    assert "1 (RTL)" in gcs and "5 (Land)" in gcs and "check --fix sets 1" in gcs
    assert sysid.startswith("MAV_GCS_SYSID = 255 but the app's system id is 1")
    assert "vehicle.system_id: 255" in sysid and "MAV_GCS_SYSID = 1" in sysid
    assert preflight.recommended_fixes("ardupilot", ARDUPILOT_DEFAULTS, APP_ID) == {
        "FS_GCS_ENABLE": 1,
        "MAV_GCS_SYSID": APP_ID,
    }


def test_ardupilot_the_apps_id_may_be_matched_either_way() -> None:
    """vehicle.system_id 255 (ArduCopter's default MAV_GCS_SYSID) is as good as the parameter
    set to the app's id."""
    params = {**ARDUPILOT_SAFE, "MAV_GCS_SYSID": 255}
    assert audit(params, app_id=255).ok
    assert not audit(params, app_id=1).ok
    assert preflight.recommended_fixes("ardupilot", params, 42) == {"MAV_GCS_SYSID": 42}


def test_ardupilot_before_4_7_the_id_parameter_is_sysid_mygcs() -> None:
    params = {**ARDUPILOT_SAFE, "MAV_GCS_SYSID": None, "SYSID_MYGCS": 255}
    result = audit(params)
    assert [r.split(" =")[0] for r in result.refusals] == ["SYSID_MYGCS"]
    assert preflight.recommended_fixes("ardupilot", params, APP_ID) == {"SYSID_MYGCS": APP_ID}


def test_ardupilot_brake_or_land_is_a_hover_for_ever_and_refused() -> None:
    result = audit({**ARDUPILOT_SAFE, "FS_GCS_ENABLE": 7})
    assert not result.ok and "hovers in BRAKE for ever" in result.refusals[0]
    fixes = preflight.recommended_fixes("ardupilot", {**ARDUPILOT_SAFE, "FS_GCS_ENABLE": 7})
    assert fixes == {"FS_GCS_ENABLE": 1}


@pytest.mark.parametrize("value", [1, 2, 3, 6])
def test_ardupilot_gcs_failsafes_that_return_pass(value: int) -> None:
    assert audit({**ARDUPILOT_SAFE, "FS_GCS_ENABLE": value}).ok


@pytest.mark.parametrize("value", [4, 5])
def test_ardupilot_a_failsafe_that_lands_where_it_is_passes_with_a_warning(value: int) -> None:
    """As PX4's COM_OBL_RC_ACT 4: not blind (the copter holds its position as it lands), but
    where it is may be the water."""
    result = audit({**ARDUPILOT_SAFE, "FS_GCS_ENABLE": value})
    assert result.ok
    assert result.warnings == [
        f"FS_GCS_ENABLE = {value}: if the app dies the copter lands where it is, "
        "on the water unless it is over the deck"
    ]


def test_ardupilot_an_unknown_gcs_failsafe_value_is_refused() -> None:
    result = audit({**ARDUPILOT_SAFE, "FS_GCS_ENABLE": 9})
    assert not result.ok and "FS_GCS_ENABLE = 9 (not a known value)" in result.refusals[0]


def test_ardupilot_fs_options_without_continue_if_landing_is_a_warning() -> None:
    """Bit 3 (8) keeps our LAND over the deck a landing when the app's heartbeat stops."""
    result = audit({**ARDUPILOT_SAFE, "FS_OPTIONS": 16})
    assert result.ok and len(result.warnings) == 1
    assert result.warnings[0].startswith("FS_OPTIONS = 16: a GCS failsafe turns a landing")
    assert audit({**ARDUPILOT_SAFE, "FS_OPTIONS": 8 | 16}).warnings == []


@pytest.mark.parametrize(
    ("key", "value", "words"),
    [
        ("GUID_TIMEOUT", 5.0, "GUID_TIMEOUT = 5: the copter flies on a dead app's last velocity"),
        ("GUID_TIMEOUT", float("nan"), "GUID_TIMEOUT = nan"),
        ("RTL_ALT", 200, "RTL_ALT = 200 cm: the failsafe's return flies home lower than 3 m"),
        ("RTL_ALT", None, "RTL_ALT could not be read"),
    ],
)
def test_ardupilot_unwise_timeouts_and_altitudes_are_warnings(
    key: str, value: float, words: str
) -> None:
    result = audit({**ARDUPILOT_SAFE, key: value})
    assert result.ok
    assert len(result.warnings) == 1 and result.warnings[0].startswith(words)


def test_ardupilot_4_7s_return_altitude_in_metres_is_judged_as_the_old_one_in_cm() -> None:
    params = {k: v for k, v in ARDUPILOT_SAFE.items() if k != "RTL_ALT"}
    assert audit({**params, "RTL_ALT_M": 15.0}).warnings == []
    assert audit({**params, "RTL_ALT_M": 2.5}).warnings == [
        "RTL_ALT_M = 2.5 m: the failsafe's return flies home lower than 3 m"
    ]


def test_ardupilot_without_the_apps_id_the_sysid_rule_is_not_judged() -> None:
    assert audit({**ARDUPILOT_SAFE, "MAV_GCS_SYSID": 255}, app_id=None).ok


def test_ardupilot_precision_landing_is_only_reported() -> None:
    assert preflight.ardupilot_notes(ARDUPILOT_SAFE) == [
        "PLND_ENABLED = 0: ArduCopter's precision landing is off"
    ]
    on = {**ARDUPILOT_SAFE, "PLND_ENABLED": 1, "PLND_TYPE": 1, "PLND_EST_TYPE": 0}
    assert preflight.ardupilot_notes(on) == ["PLND_ENABLED = 1, PLND_TYPE = 1, PLND_EST_TYPE = 0"]
    assert audit(on).ok and audit(on).warnings == []


# -- health words --------------------------------------------------------------------------------
def cache_disarmed_in(mode: str, armable: bool) -> TelemetryCache:
    c = TelemetryCache()
    c.health = Stamped(Health(armable, True, True, True), 0.0)
    c.position = Stamped(PositionNed(0.0, 0.0, 0.0, 0.0, 0.0, 0.0), 0.0)
    c.armed = Stamped(False, 0.0)
    c.flight_mode = Stamped(mode, 0.0)
    return c


def test_disarmed_in_offboard_is_named_for_px4_only() -> None:
    """On ArduPilot OFFBOARD is GUIDED, where the copter arms: no PX4 explanation there."""
    c = cache_disarmed_in("OFFBOARD", armable=False)
    px4 = preflight.health_problems(c, texts=False)
    assert px4[-1].startswith("disarmed in OFFBOARD (PX4 refuses")
    assert preflight.health_problems(c, texts=False, autopilot="ardupilot") == [
        "not armable (pre-arm checks failing)"
    ]
    assert preflight.healthy(cache_disarmed_in("OFFBOARD", armable=True))
