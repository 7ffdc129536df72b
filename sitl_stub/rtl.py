"""PX4's Return mode as one flight mode with four phases (AUTO_RTL throughout)::

    CLIMB (to RTL_RETURN_ALT above home, if lower) ─► RETURN (at MPC_XY_CRUISE) ─►
    DESCEND (to RTL_DESCEND_ALT above home) ─► LAND (PX4's landing profile, at home)
    entered while landed ─► IDLE: stays on the ground, motors at idle, until disarmed

PX4 does not take off again for a Return entered on the ground ("For safety reasons don't go
into Return if landed": ``RtlDirect::getActivationState``, docs/FACTS.md §7).

Home is where the vehicle armed. PX4 also loiters RTL_LAND_DELAY before landing; the stub does not.
"""

from __future__ import annotations

import enum
import math

import numpy as np
from numpy.typing import NDArray

from sitl_stub import guidance
from sitl_stub.params import ParamTable

FloatArray = NDArray[np.float64]

RTL_ARRIVE_M = 0.5
"""Horizontal distance to home at which RTL stops returning and starts descending."""


class RtlPhase(enum.Enum):
    CLIMB = "climb"
    RETURN = "return"
    DESCEND = "descend"
    LAND = "land"
    IDLE = "idle"


class Rtl:
    def __init__(self, params: ParamTable) -> None:
        self.params = params
        self.phase = RtlPhase.CLIMB
        self._return_down_m = 0.0

    @property
    def descending(self) -> bool:
        return self.phase in (RtlPhase.DESCEND, RtlPhase.LAND)

    def enter(self, pos: FloatArray, home: FloatArray, landed: bool = False) -> None:
        """Return at RTL_RETURN_ALT, or higher if the vehicle already is (as PX4 does); on the
        ground (PX4's land detector says ``landed``), not at all."""
        self._return_down_m = min(float(pos[2]), float(home[2]) - self.params.get("RTL_RETURN_ALT"))
        self.phase = RtlPhase.IDLE if landed else RtlPhase.CLIMB

    def command(
        self,
        pos: FloatArray,
        home: FloatArray,
        height_m: float,
        cruise_m_s: float | None,
        blind: bool,
    ) -> FloatArray:
        """Velocity for the current phase; ``height_m`` is the rangefinder's reading."""
        p = self.params
        lim = guidance.limits_from(p)
        if self.phase == RtlPhase.IDLE:
            return np.zeros(3)
        if self.phase == RtlPhase.CLIMB:
            target = np.array([pos[0], pos[1], self._return_down_m])
            return guidance.climb_to(pos, target, lim.up_m_s, lim)
        if self.phase == RtlPhase.RETURN:
            speed = min(lim.xy_m_s, cruise_m_s or p.get("MPC_XY_CRUISE"))
            cruise = guidance.Limits(speed, lim.up_m_s, lim.down_m_s)
            target = np.array([home[0], home[1], self._return_down_m])
            return guidance.hold(pos, target, cruise, blind=blind)
        if self.phase == RtlPhase.DESCEND:
            target = np.array([home[0], home[1], home[2] - p.get("RTL_DESCEND_ALT")])
            return guidance.hold(pos, target, lim, blind=blind)
        return guidance.land(
            pos, home[:2], height_m, guidance.land_profile_from(p), lim, blind=blind
        )

    def advance(self, pos: FloatArray, home: FloatArray) -> str | None:
        """Move to the next phase when this one is done; returns a STATUSTEXT for the change."""
        alt_rad = self.params.get("NAV_MC_ALT_RAD")
        if self.phase == RtlPhase.CLIMB and pos[2] - self._return_down_m < alt_rad:
            self.phase = RtlPhase.RETURN
            return "RTL: returning"
        if (
            self.phase == RtlPhase.RETURN
            and math.hypot(pos[0] - home[0], pos[1] - home[1]) < RTL_ARRIVE_M
        ):
            self.phase = RtlPhase.DESCEND
            return "RTL: descending"
        height_above_home = float(home[2] - pos[2])
        if (
            self.phase == RtlPhase.DESCEND
            and height_above_home < self.params.get("RTL_DESCEND_ALT") + alt_rad
        ):
            self.phase = RtlPhase.LAND
            return "RTL: landing"
        return None
