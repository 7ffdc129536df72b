"""ArduCopter's speed limits, landing profile and RTL, from its parameters (ArduPilot units: cm).

RTL is one mode with five phases::

    CLIMB (to RTL_ALT above home, or stay higher) ─► RETURN (at RTL_SPEED, 0: WPNAV_SPEED) ─►
    LOITER (RTL_LOIT_TIME above home) ─► LAND (LAND mode's profile)   [RTL_ALT_FINAL 0]
                                      └► FINAL (hover at RTL_ALT_FINAL) [RTL_ALT_FINAL > 0]

The landing descends at LAND_SPEED_HIGH (0: WPNAV_SPEED_DN) above LAND_ALT_LOW and at
LAND_SPEED below it, holding the horizontal point (it follows nothing that moves below).
"""

from __future__ import annotations

import enum
import math

import numpy as np
from numpy.typing import NDArray

from sitl_stub import guidance
from sitl_stub.params import ParamTable

FloatArray = NDArray[np.float64]

XY_LIMIT_M_S = 12.0
"""Horizontal limit of GUIDED and the position-holding modes (ArduCopter LOIT_SPEED is 12.5)."""
ARRIVE_M = 0.5
"""RTL stops returning and starts its loiter this close to home (horizontally)."""
ALT_ACCEPT_M = 0.3
"""A climb is complete this close to its height."""


def copter_limits(p: ParamTable) -> guidance.Limits:
    return guidance.Limits(
        XY_LIMIT_M_S, p.get("WPNAV_SPEED_UP") / 100.0, p.get("WPNAV_SPEED_DN") / 100.0
    )


def land_profile(p: ParamTable) -> guidance.LandProfile:
    high = p.get("LAND_SPEED_HIGH") or p.get("WPNAV_SPEED_DN")
    low_alt = p.get("LAND_ALT_LOW") / 100.0
    return guidance.LandProfile(high / 100.0, p.get("LAND_SPEED") / 100.0, low_alt, low_alt)


class RtlPhase(enum.Enum):
    CLIMB = "climb"
    RETURN = "return"
    LOITER = "loiter"
    LAND = "land"
    FINAL = "final"


class CopterRtl:
    def __init__(self, params: ParamTable) -> None:
        self.params = params
        self.phase = RtlPhase.CLIMB
        self._return_down_m = 0.0
        self._loiter_until_s = 0.0

    @property
    def descending(self) -> bool:
        return self.phase == RtlPhase.LAND

    def enter(self, pos: FloatArray, home: FloatArray) -> None:
        """Return at RTL_ALT above home, or at the height the copter already is above that."""
        rtl_alt_m = self.params.get("RTL_ALT") / 100.0
        self._return_down_m = min(float(pos[2]), float(home[2]) - rtl_alt_m)
        self.phase = RtlPhase.CLIMB

    def command(
        self,
        pos: FloatArray,
        home: FloatArray,
        height_m: float,
        cruise_m_s: float | None,
        blind: bool,
    ) -> FloatArray:
        p = self.params
        lim = copter_limits(p)
        if self.phase == RtlPhase.CLIMB:
            target = np.array([pos[0], pos[1], self._return_down_m])
            return guidance.climb_to(pos, target, lim.up_m_s, lim)
        if self.phase == RtlPhase.RETURN:
            speed = cruise_m_s or (p.get("RTL_SPEED") or p.get("WPNAV_SPEED")) / 100.0
            cruise = guidance.Limits(min(speed, lim.xy_m_s), lim.up_m_s, lim.down_m_s)
            target = np.array([home[0], home[1], self._return_down_m])
            return guidance.hold(pos, target, cruise, blind=blind)
        if self.phase in (RtlPhase.LOITER, RtlPhase.FINAL):
            down = self._return_down_m
            if self.phase == RtlPhase.FINAL:
                down = float(home[2]) - p.get("RTL_ALT_FINAL") / 100.0
            return guidance.hold(pos, np.array([home[0], home[1], down]), lim, blind=blind)
        return guidance.land(pos, home[:2], height_m, land_profile(p), lim, blind=blind)

    def advance(self, pos: FloatArray, home: FloatArray, t_s: float) -> str | None:
        """Move to the next phase when this one is done; returns a STATUSTEXT for the change."""
        if self.phase == RtlPhase.CLIMB and pos[2] - self._return_down_m < ALT_ACCEPT_M:
            self.phase = RtlPhase.RETURN
            return "RTL: returning"
        if (
            self.phase == RtlPhase.RETURN
            and math.hypot(pos[0] - home[0], pos[1] - home[1]) < ARRIVE_M
        ):
            self.phase = RtlPhase.LOITER
            self._loiter_until_s = t_s + self.params.get("RTL_LOIT_TIME") / 1000.0
            return "RTL: above home"
        if self.phase == RtlPhase.LOITER and t_s >= self._loiter_until_s:
            final = self.params.get("RTL_ALT_FINAL") > 0
            self.phase = RtlPhase.FINAL if final else RtlPhase.LAND
            return "RTL: final descent" if final else "RTL: landing"
        return None
