"""Preflight: the checks before arming, as pure functions of what the autopilot reports.

- ``failsafe_audit``: the autopilot's own failsafe parameters, judged for a flight over water.
  A setting with which the death of the app (or of its link) makes the vehicle descend blind or
  drop is a *refusal* (exit 4, nothing armed); a setting that is merely unwise is a *warning*
  (logged). ``flightapp check --fix`` sets the recommended values (``recommended_fixes``).
- ``health_problems``: why a vehicle is not ready to arm, in words, from the health flags and the
  autopilot's last status texts (real PX4 says nothing when it stays unarmable after a landing in
  offboard: docs/FACTS.md §7).

One rule for both autopilots: a configuration in which the death of the app leaves the vehicle
hovering for ever or descending blind over the water is refused, naming the parameter and the safe
values.

PX4 (docs/FACTS.md §7, measured on PX4 SITL): with ``COM_OBL_RC_ACT`` 0, 1 or 2 and no RC, PX4
falls back to an RC mode that cannot run and descends at ≈ 0.6 m/s holding no position (a SIGKILL
at 6 m touched down 3.2 m from the boat, in the water); 3 (Return), 4 (Land where it is) and 5
(Hold) keep the position without RC; 6 (Terminate) and 7 (Disarm) drop the vehicle.

ArduCopter (docs/FACTS.md §7, measured on ArduCopter SITL): when the app dies in GUIDED the copter
flies on its last velocity for ``GUID_TIMEOUT`` (3 s) and then hovers in GUIDED for ever, unless
the GCS failsafe takes it: ``FS_GCS_ENABLE`` (default 0, off) watches heartbeats from
``MAV_GCS_SYSID`` (default 255) only and is skipped while that id was never heard, so the app's
own system id must be ``MAV_GCS_SYSID``. With the ids matched it fired 4.3 s after a SIGKILL and
RTL landed at home. The values of ``FS_GCS_ENABLE`` and ``FS_OPTIONS`` are read in ArduCopter's
source (``events.cpp``, ``defines.h``, ``Copter.h``), not measured.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

PX4_OFFBOARD_LOSS_SAFE = {3: "Return", 4: "Land", 5: "Hold"}
"""``COM_OBL_RC_ACT`` values that hold or recover the position without RC."""
PX4_OFFBOARD_LOSS_BLIND = {
    0: "Position (needs RC: without it a blind descent)",
    1: "Altitude (needs RC: without it a blind descent)",
    2: "Manual (needs RC: without it a blind descent)",
    6: "Terminate (drops the vehicle)",
    7: "Disarm (drops the vehicle)",
}
PX4_DATALINK_LOSS_DROP = {5: "Terminate", 6: "Disarm"}
"""``NAV_DLL_ACT`` values that drop the vehicle when the link is lost."""
RECOMMENDED_PX4 = {"COM_OBL_RC_ACT": 5, "NAV_DLL_ACT": 2}
"""What ``check --fix`` sets where the value found is refused: Hold on offboard loss (the pilot
or the app can take it from there; Return would land at home, which over water may be the sea),
Return on data-link loss."""
MAX_OFFBOARD_LOSS_T_S = 2.0
"""``COM_OF_LOSS_T`` above this: the vehicle flies on the last setpoint for too long."""

ARDUPILOT_GCS_FAILSAFE_SAFE = {
    1: "RTL",
    2: "RTL",
    3: "SmartRTL or RTL",
    4: "SmartRTL or Land",
    5: "Land",
    6: "DO_LAND_START or RTL",
}
"""``FS_GCS_ENABLE`` values that take the copter somewhere when the app's heartbeat stops (2 was
"continue in AUTO" before 4.0 and is RTL now)."""
ARDUPILOT_GCS_FAILSAFE_HOVER = {
    0: "Disabled: when the app dies the copter hovers in GUIDED for ever",
    7: "Brake or Land: when the app dies the copter hovers in BRAKE for ever",
}
ARDUPILOT_GCS_FAILSAFE_LANDS_HERE = {4, 5}
"""Land where the copter is (4 when SmartRTL has no path): over the water unless over the deck."""
ARDUPILOT_GCS_SYSID_NAMES = ("MAV_GCS_SYSID", "SYSID_MYGCS")
"""The id the GCS failsafe watches: ``MAV_GCS_SYSID`` from 4.7 (measured), ``SYSID_MYGCS``
before (its old name)."""
FS_OPTION_CONTINUE_IF_LANDING = 8
"""``FS_OPTIONS`` bit 3: a failsafe does not interrupt a landing (ArduCopter ``Copter.h``)."""
RECOMMENDED_ARDUPILOT = {"FS_GCS_ENABLE": 1}
"""What ``check --fix`` sets where ``FS_GCS_ENABLE`` is refused: RTL (home is where the copter
armed: the pad, not the water); ``MAV_GCS_SYSID`` is set to the app's own system id."""
MAX_GUIDED_TIMEOUT_S = 3.0
"""``GUID_TIMEOUT`` above ArduCopter's default (3 s, measured: ≈ 0.9 m lower after a SIGKILL at
6 m): the copter flies on the dead app's last velocity for longer."""
MIN_RTL_ALT_CM = 300
"""``RTL_ALT`` (cm; ``RTL_ALT_M`` in m from 4.7) below this: the failsafe's return flies home
lower than 3 m (a judgement, not a measurement: the height of a boat's rigging); ArduCopter's
default is 1500."""


@dataclass(frozen=True)
class Audit:
    refusals: list[str]
    warnings: list[str]

    @property
    def ok(self) -> bool:
        return not self.refusals


def failsafe_audit(
    autopilot: str, params: dict[str, float | int | None], app_system_id: int | None = None
) -> Audit:
    """Judge the failsafe parameters (``None``: could not be read); ``app_system_id`` is the
    app's own MAVLink system id (ArduPilot's GCS failsafe must hear it)."""
    refusals: list[str] = []
    warnings = [f"{k} could not be read" for k, v in params.items() if v is None]
    if autopilot == "px4":
        _audit_px4(params, refusals, warnings)
    elif autopilot == "ardupilot":
        _audit_ardupilot(params, app_system_id, refusals, warnings)
    return Audit(refusals, warnings)


def _audit_px4(
    params: dict[str, float | int | None], refusals: list[str], warnings: list[str]
) -> None:
    act = params.get("COM_OBL_RC_ACT")
    if act is not None and int(act) in PX4_OFFBOARD_LOSS_BLIND:
        safe = ", ".join(f"{k} ({v})" for k, v in PX4_OFFBOARD_LOSS_SAFE.items())
        refusals.append(
            f"COM_OBL_RC_ACT = {int(act)} ({PX4_OFFBOARD_LOSS_BLIND[int(act)]}): if the app "
            f"stops, the vehicle would come down over the water; safe values: {safe} "
            "(flightapp check --fix sets 5)"
        )
    dll = params.get("NAV_DLL_ACT")
    if dll is not None and int(dll) in PX4_DATALINK_LOSS_DROP:
        refusals.append(
            f"NAV_DLL_ACT = {int(dll)} ({PX4_DATALINK_LOSS_DROP[int(dll)]}): a lost link "
            "would drop the vehicle; safe values: 1 (Hold), 2 (Return), 3 (Land) "
            "(flightapp check --fix sets 2)"
        )
    elif dll == 0:
        warnings.append("NAV_DLL_ACT = 0: the autopilot does nothing on data-link loss")
    t = params.get("COM_OF_LOSS_T")
    if t is not None and (not math.isfinite(t) or t > MAX_OFFBOARD_LOSS_T_S):
        warnings.append(
            f"COM_OF_LOSS_T = {t}: offboard loss is noticed late (> {MAX_OFFBOARD_LOSS_T_S:g} s)"
        )


def _gcs_sysid(params: dict[str, float | int | None]) -> tuple[str, int | None]:
    """The GCS failsafe's id parameter that was read (name, value), new name first."""
    for name in ARDUPILOT_GCS_SYSID_NAMES:
        value = params.get(name)
        if value is not None:
            return name, int(value)
    return ARDUPILOT_GCS_SYSID_NAMES[0], None


def _audit_ardupilot(
    params: dict[str, float | int | None],
    app_system_id: int | None,
    refusals: list[str],
    warnings: list[str],
) -> None:
    """docs/FACTS.md §7 (ArduCopter): the app's death must reach the GCS failsafe, and the
    failsafe must take the copter somewhere rather than leave it hovering."""
    fs = params.get("FS_GCS_ENABLE")
    if fs is not None and int(fs) not in ARDUPILOT_GCS_FAILSAFE_SAFE:
        what = ARDUPILOT_GCS_FAILSAFE_HOVER.get(int(fs), "not a known value")
        safe = ", ".join(f"{k} ({v})" for k, v in ARDUPILOT_GCS_FAILSAFE_SAFE.items())
        refusals.append(
            f"FS_GCS_ENABLE = {int(fs)} ({what}); safe values: {safe} "
            f"(flightapp check --fix sets {RECOMMENDED_ARDUPILOT['FS_GCS_ENABLE']})"
        )
    elif fs is not None and int(fs) in ARDUPILOT_GCS_FAILSAFE_LANDS_HERE:
        warnings.append(
            f"FS_GCS_ENABLE = {int(fs)}: if the app dies the copter lands where it is, "
            "on the water unless it is over the deck"
        )
    name, gcs_id = _gcs_sysid(params)
    if gcs_id is not None and app_system_id is not None and gcs_id != app_system_id:
        refusals.append(
            f"{name} = {gcs_id} but the app's system id is {app_system_id}: ArduCopter's GCS "
            "failsafe watches only that id and never hears the app, so if the app dies the "
            f"copter hovers in GUIDED for ever; set vehicle.system_id: {gcs_id} or "
            f"{name} = {app_system_id} (flightapp check --fix sets {name})"
        )
    options = params.get("FS_OPTIONS")
    if options is not None and fs and not int(options) & FS_OPTION_CONTINUE_IF_LANDING:
        warnings.append(
            f"FS_OPTIONS = {int(options)}: a GCS failsafe turns a landing on the deck into "
            f"the FS_GCS_ENABLE action; +{FS_OPTION_CONTINUE_IF_LANDING} (bit 3) continues it"
        )
    t = params.get("GUID_TIMEOUT")
    if t is not None and (not math.isfinite(t) or t > MAX_GUIDED_TIMEOUT_S):
        warnings.append(
            f"GUID_TIMEOUT = {t:g}: the copter flies on a dead app's last velocity for more "
            f"than {MAX_GUIDED_TIMEOUT_S:g} s"
        )
    rtl, rtl_m = params.get("RTL_ALT"), params.get("RTL_ALT_M")
    if rtl is not None and rtl < MIN_RTL_ALT_CM:
        warnings.append(
            f"RTL_ALT = {int(rtl)} cm: the failsafe's return flies home lower than "
            f"{MIN_RTL_ALT_CM / 100:g} m"
        )
    elif rtl is None and rtl_m is not None and rtl_m * 100.0 < MIN_RTL_ALT_CM:
        warnings.append(
            f"RTL_ALT_M = {rtl_m:g} m: the failsafe's return flies home lower than "
            f"{MIN_RTL_ALT_CM / 100:g} m"
        )


def ardupilot_notes(params: dict[str, float | int | None]) -> list[str]:
    """What is only reported: ArduPilot's own precision landing (``PLND_*``), which the app's
    landing does not use (issue 12 item 3 will feed it)."""
    enabled = params.get("PLND_ENABLED")
    if enabled is None:
        return []
    if not enabled:
        return ["PLND_ENABLED = 0: ArduCopter's precision landing is off"]
    kind = params.get("PLND_TYPE")
    est = params.get("PLND_EST_TYPE")
    return [f"PLND_ENABLED = {int(enabled)}, PLND_TYPE = {kind}, PLND_EST_TYPE = {est}"]


def recommended_fixes(
    autopilot: str, params: dict[str, float | int | None], app_system_id: int | None = None
) -> dict[str, int]:
    """The parameters ``check --fix`` would set: those whose value the audit refuses."""
    out = {}
    if autopilot == "px4":
        act = params.get("COM_OBL_RC_ACT")
        if act is not None and int(act) in PX4_OFFBOARD_LOSS_BLIND:
            out["COM_OBL_RC_ACT"] = RECOMMENDED_PX4["COM_OBL_RC_ACT"]
        dll = params.get("NAV_DLL_ACT")
        if dll is not None and int(dll) in PX4_DATALINK_LOSS_DROP:
            out["NAV_DLL_ACT"] = RECOMMENDED_PX4["NAV_DLL_ACT"]
    elif autopilot == "ardupilot":
        fs = params.get("FS_GCS_ENABLE")
        if fs is not None and int(fs) not in ARDUPILOT_GCS_FAILSAFE_SAFE:
            out["FS_GCS_ENABLE"] = RECOMMENDED_ARDUPILOT["FS_GCS_ENABLE"]
        name, gcs_id = _gcs_sysid(params)
        if gcs_id is not None and app_system_id is not None and gcs_id != app_system_id:
            out[name] = app_system_id
    return out


def healthy(cache: Any) -> bool:
    """Ready to arm: armable, global position and home known, a local position arriving."""
    return not health_problems(cache, texts=False)


def health_problems(
    cache: Any, *, texts: bool = True, last_texts: int = 3, autopilot: str = "px4"
) -> list[str]:
    """Why the vehicle is not ready, one phrase per missing flag (empty: ready), followed by
    the autopilot's last status texts when ``texts``."""
    h = cache.health.value if cache.health else None
    out = []
    if h is None:
        out.append("no health report from the autopilot")
    else:
        if not h.armable:
            out.append("not armable (pre-arm checks failing)")
        if not h.global_position_ok:
            out.append("no global position")
        if not h.home_ok:
            out.append("no home position")
    if not cache.position:
        out.append("no local position")
    mode = cache.flight_mode.value if cache.flight_mode else None
    disarmed = not (cache.armed and cache.armed.value)
    if out and autopilot == "px4" and mode == "OFFBOARD" and disarmed:
        out.append("disarmed in OFFBOARD (PX4 refuses to arm until the mode changes)")
    if out and texts:
        said = [s.value for s in list(cache.status_texts)[-last_texts:]]
        if said:
            out.append("the autopilot said: " + " | ".join(said))
    return out
