"""Preflight: the checks before arming, as pure functions of what the autopilot reports.

- ``failsafe_audit``: the autopilot's own failsafe parameters, judged for a flight over water.
  A setting with which the death of the app (or of its link) makes the vehicle descend blind or
  drop is a *refusal* (exit 4, nothing armed); a setting that is merely unwise is a *warning*
  (logged). ``flightapp check --fix`` sets the recommended values (``recommended_fixes``).
- ``health_problems``: why a vehicle is not ready to arm, in words, from the health flags and the
  autopilot's last status texts (real PX4 says nothing when it stays unarmable after a landing in
  offboard: docs/FACTS.md §7).

Facts relied on (docs/FACTS.md §7, measured on PX4 SITL): with ``COM_OBL_RC_ACT`` 0, 1 or 2 and no
RC, PX4 falls back to an RC mode that cannot run and descends at ≈ 0.6 m/s holding no position (a
SIGKILL at 6 m touched down 3.2 m from the boat, in the water); 3 (Return), 4 (Land where it is)
and 5 (Hold) keep the position without RC; 6 (Terminate) and 7 (Disarm) drop the vehicle.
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


@dataclass(frozen=True)
class Audit:
    refusals: list[str]
    warnings: list[str]

    @property
    def ok(self) -> bool:
        return not self.refusals


def failsafe_audit(autopilot: str, params: dict[str, float | int | None]) -> Audit:
    """Judge the failsafe parameters (``None``: could not be read)."""
    refusals: list[str] = []
    warnings = [f"{k} could not be read" for k, v in params.items() if v is None]
    if autopilot == "px4":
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
                f"COM_OF_LOSS_T = {t}: offboard loss is noticed late"
                f" (> {MAX_OFFBOARD_LOSS_T_S:g} s)"
            )
    elif params.get("FS_GCS_ENABLE") == 0:
        warnings.append("FS_GCS_ENABLE = 0: no failsafe on ground-station link loss")
    return Audit(refusals, warnings)


def recommended_fixes(autopilot: str, params: dict[str, float | int | None]) -> dict[str, int]:
    """The parameters ``check --fix`` would set: those whose value the audit refuses."""
    if autopilot != "px4":
        return {}
    out = {}
    act = params.get("COM_OBL_RC_ACT")
    if act is not None and int(act) in PX4_OFFBOARD_LOSS_BLIND:
        out["COM_OBL_RC_ACT"] = RECOMMENDED_PX4["COM_OBL_RC_ACT"]
    dll = params.get("NAV_DLL_ACT")
    if dll is not None and int(dll) in PX4_DATALINK_LOSS_DROP:
        out["NAV_DLL_ACT"] = RECOMMENDED_PX4["NAV_DLL_ACT"]
    return out


def healthy(cache: Any) -> bool:
    """Ready to arm: armable, global position and home known, a local position arriving."""
    return not health_problems(cache, texts=False)


def health_problems(cache: Any, *, texts: bool = True, last_texts: int = 3) -> list[str]:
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
    if out and mode == "OFFBOARD" and not (cache.armed and cache.armed.value):
        out.append("disarmed in OFFBOARD (PX4 refuses to arm until the mode changes)")
    if out and texts:
        said = [s.value for s in list(cache.status_texts)[-last_texts:]]
        if said:
            out.append("the autopilot said: " + " | ".join(said))
    return out
