"""The take-off watch: while the autopilot flies the take-off, the mission's camera, detector and
estimator are fed at the control rate, so that a boat under way is still known when the search
begins (docs/ESTIMATION.md, "The take-off watch and the search datum")."""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable
from typing import TYPE_CHECKING

from flightapp.errors import FlightappError, WaitTimeout
from flightapp.mission_io import snapshot_of
from flightapp.telemetry import TelemetryCache

if TYPE_CHECKING:
    from flightapp.mission_loop import ControlLoop

log = logging.getLogger("flightapp.mission")

WATCH_MIN_HEIGHT_M = 3.0
"""The take-off watch uses detections from this height above home up: lower, the deck (if any)
overflows the view and the take-off pad looks like one. In the stub the pad under the vehicle
was detected up to 2.07 m in one climb and up to 4.25 m in another (2026-12-23): this floor
removes the lowest sightings, not all of them; a datum on the pad gives a search around home,
as without the watch."""


async def watch_takeoff(
    loop: ControlLoop, what: str, done: Callable[[TelemetryCache], bool], timeout_s: float
) -> None:
    """Wait for the take-off (``done``, else ``WaitTimeout``) while the autopilot flies it,
    feeding the camera's frames, the detector and the estimator at the control rate: a boat
    under way sails out of the view in the climb (2 m/s: 11 m in a 5.6 s climb to 8 m), and
    the search then starts from where the estimate says it went. Nothing is sent to the
    vehicle. A fault here only ends the watching: the take-off is the autopilot's, and the
    control loop's fault rules apply once it begins."""
    period = 1.0 / loop.cfg.mission.control_rate_hz
    deadline = loop.clock.now() + timeout_s
    watching, frames, used = True, 0, 0
    while not done(loop.vehicle.cache):
        if loop.clock.now() >= deadline:
            raise WaitTimeout(f"{what}: not within {timeout_s:g} s")
        if watching:
            try:
                seq = loop.intake.last_seq
                await loop.intake.update()
                frames += loop.intake.last_seq != seq
                snap = snapshot_of(loop.vehicle.cache, loop.clock.now(), loop.m.home_ned)
                high = snap.height_m is not None and snap.height_m >= WATCH_MIN_HEIGHT_M
                cache = loop.vehicle.cache
                used += loop.steering.observe(loop.intake, cache, snap.height_m, use=high)
            except (FlightappError, asyncio.CancelledError):
                raise
            except Exception as e:
                log.exception("fault while watching the take-off; watching stopped")
                loop.m.event("fault", error=f"take-off watch: {type(e).__name__}: {e}")
                watching = False
        await loop.clock.sleep(period)
    tracker = loop.steering.tracker
    est = None if tracker is None else tracker.estimate(loop.clock.now())
    loop.m.event(
        "takeoff_watch",
        frames=frames,
        detections_used=used,
        estimate=None if est is None else est.as_dict(),
    )
