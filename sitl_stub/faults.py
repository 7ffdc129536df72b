"""Fault injection: scenario faults at their sim time, and faults requested while running.

Each kind goes to the part it impairs: the MAVLink link (loss, latency, cut), the autopilot
(pilot mode switch, position loss), the world (battery drain, wind gust, the boat's turn) or the
camera (blackout, frame delay). A duration of 0 for loss/latency means "for the rest of the run".
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import replace
from typing import Any, Protocol

import numpy as np

from sitl_stub.flightcontroller import FlightController
from sitl_stub.link import UdpLink
from sitl_stub.scenario import Fault, FaultKind

log = logging.getLogger("sitl_stub.faults")

CAMERA_KINDS = frozenset({FaultKind.CAMERA_BLACKOUT, FaultKind.FRAME_DELAY})


class CameraFaults(Protocol):
    def apply_fault(self, fault: Fault) -> None: ...


def _until(now_s: float, duration_s: float) -> float:
    return now_s + duration_s if duration_s > 0 else math.inf


class FaultInjector:
    def __init__(
        self,
        faults: list[Fault],
        autopilot: FlightController,
        link: UdpLink,
        camera: CameraFaults | None,
        record: Callable[[str, dict[str, Any]], None],
    ) -> None:
        self._pending = sorted(faults, key=lambda f: f.at_s)
        self.ap, self.link, self.camera, self._record = autopilot, link, camera, record

    def apply_due(self) -> None:
        now = self.ap.t_s
        while self._pending and self._pending[0].at_s <= now + 1e-9:
            self.apply(self._pending.pop(0))

    def apply(self, fault: Fault) -> None:
        """Apply one fault now (its ``at_s`` is not looked at)."""
        now, ap, link, k = self.ap.t_s, self.ap, self.link, fault.kind
        self._record("fault", {"fault": fault.model_dump(mode="json", exclude_defaults=True)})
        log.warning(
            "fault at %.2f s: %s", now, fault.model_dump(mode="json", exclude_defaults=True)
        )
        if k in CAMERA_KINDS:
            if self.camera is None:
                log.warning("camera fault %s ignored: the camera is off", k)
            else:
                self.camera.apply_fault(fault)
        elif k == FaultKind.LINK_LOSS:
            link.set_loss(fault.value, _until(now, fault.duration_s))
        elif k == FaultKind.LINK_LATENCY:
            link.set_latency(fault.value, _until(now, fault.duration_s), fault.jitter_s)
        elif k == FaultKind.LINK_CUT:
            link.cut(now + fault.duration_s)
        elif k == FaultKind.UPLINK_CUT:
            link.cut_uplink(now + fault.duration_s)
        elif k == FaultKind.PILOT_MODE:
            ap.request_pilot_mode(fault.mode)
        elif k == FaultKind.POSITION_LOSS:
            ap.lose_position(fault.duration_s)
        elif k == FaultKind.BATTERY_DRAIN:
            v = ap.world.vehicle
            frac = max(0.0, float(v.battery_frac) - fault.value)
            ap.world.vehicle = replace(v, battery_frac=np.asarray(frac))
        elif k == FaultKind.WIND_GUST:
            to_rad = math.radians(fault.from_deg + 180.0)  # blows *from* from_deg
            ap.world.inject_gust(fault.value * math.cos(to_rad), fault.value * math.sin(to_rad))
        elif k == FaultKind.BOAT_TURN:
            ap.world.turn_boat(math.radians(fault.value), fault.duration_s)
