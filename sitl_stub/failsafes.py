"""Failsafe decisions, PX4-style: which condition fires which action. Pure: no mode switching here.

The autopilot gives a ``FailsafeInputs`` snapshot every step and executes what comes back.

    offboard loss   OFFBOARD, airborne, no setpoint for COM_OF_LOSS_T ─► COM_OBL_RC_ACT   (clears)
    position loss   OFFBOARD/AUTO_* (not LAND), airborne, no estimate ─► LAND (blind)  (clears)
    data link loss  airborne, a GCS/companion was heard, silent for COM_DL_LOSS_T ─► NAV_DLL_ACT
                    fires once per outage:  OK ──silent──► TRIPPED ──heartbeat──► OK
    battery         below BAT_LOW_THR, then BAT_CRIT_THR ─► a warning each (COM_LOW_BAT_ACT 0)

"(clears)": PX4 treats these as mode fallbacks (``Failsafe::checkModeFallback``): the user's mode
stays the intended one and the vehicle returns to it once the condition clears; a data-link
action stays until a mode change or a disarm (``ClearCondition::OnModeChangeOrDisarm``;
docs/FACTS.md §7). The autopilot carries that out; a ``Trigger`` only says which kind it is.

Not modelled: COM_FAIL_ACT_T (PX4 holds 5 s before most actions when an RC could take over; the
stub has no RC), RC loss (no RC), geofence, low-battery actions other than the warning.
"""

from __future__ import annotations

from dataclasses import dataclass

from sitl_stub.modes import (
    DATALINK_LOSS_ACTIONS,
    OFFBOARD_LOSS_ACTIONS,
    FailsafeAction,
    FlightMode,
)
from sitl_stub.params import ParamTable

BATTERY_WARN_FRAC = (0.15, 0.07)
"""PX4 BAT_LOW_THR and BAT_CRIT_THR."""


@dataclass(frozen=True)
class FailsafeInputs:
    t_s: float
    armed: bool
    landed: bool
    mode: FlightMode
    setpoint_t_s: float
    position_ok: bool
    gcs_heartbeat_t_s: float | None
    battery_frac: float


@dataclass(frozen=True)
class Trigger:
    """``action`` NONE is a warning only. ``clears``: a mode fallback that ends with its
    condition (offboard or position loss), not a latched action (data link loss)."""

    action: FailsafeAction
    why: str
    clears: bool = False


class FailsafeMonitor:
    def __init__(self, params: ParamTable) -> None:
        self.params = params
        self.datalink_tripped = False
        self._battery_level = 0

    def gcs_heard(self) -> bool:
        """A GCS heartbeat arrived; True if it ends a data-link outage."""
        regained, self.datalink_tripped = self.datalink_tripped, False
        return regained

    def check(self, inp: FailsafeInputs) -> list[Trigger]:
        out = self._battery(inp)
        if not inp.armed or inp.landed:
            return out
        p = self.params
        if inp.mode == FlightMode.OFFBOARD and inp.t_s - inp.setpoint_t_s > p.get("COM_OF_LOSS_T"):
            action = OFFBOARD_LOSS_ACTIONS[int(p.get("COM_OBL_RC_ACT"))]
            out.append(Trigger(action, "offboard control lost", clears=True))
        autonomous = inp.mode == FlightMode.OFFBOARD or inp.mode.main == 4
        if not inp.position_ok and autonomous and inp.mode != FlightMode.AUTO_LAND:
            out.append(
                Trigger(FailsafeAction.LAND, "no position estimate, blind land", clears=True)
            )
        dll = self._datalink(inp)
        if dll is not None:
            out.append(dll)
        return out

    def _datalink(self, inp: FailsafeInputs) -> Trigger | None:
        action = DATALINK_LOSS_ACTIONS.get(int(self.params.get("NAV_DLL_ACT")), FailsafeAction.NONE)
        if action == FailsafeAction.NONE or self.datalink_tripped or inp.gcs_heartbeat_t_s is None:
            return None
        if inp.t_s - inp.gcs_heartbeat_t_s <= self.params.get("COM_DL_LOSS_T"):
            return None
        self.datalink_tripped = True
        return Trigger(action, "data link lost")

    def _battery(self, inp: FailsafeInputs) -> list[Trigger]:
        n = self._battery_level
        if n >= len(BATTERY_WARN_FRAC) or inp.battery_frac >= BATTERY_WARN_FRAC[n]:
            return []
        self._battery_level += 1
        level = ("Low", "Critical")[n]
        return [Trigger(FailsafeAction.NONE, f"{level} battery level ({inp.battery_frac:.0%})")]
