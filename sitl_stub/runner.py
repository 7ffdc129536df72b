"""The stub process's main loop: world + autopilot at 100 Hz sim time, paced to the wall clock.

One thread owns the simulation. Each turn it handles what arrived on the MAVLink socket, steps the
world up to ``(wall - start) × speed`` (applying due faults and feeding the camera after every
step, with ``world_lock`` held), turns autopilot events into STATUSTEXTs and log lines, sends the
due telemetry, then sleeps in ``select`` on the socket until the next step is due, so a command is
answered as soon as it arrives. Signals only set flags: SIGINT/SIGTERM end the run, SIGUSR1 writes
the outcome now. The outcome is also written at every exit.
"""

from __future__ import annotations

import logging
import math
import queue
import select
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from types import FrameType
from typing import Any, Protocol

from sitl_stub.autopilot import Event, Severity
from sitl_stub.eventlog import EventLog
from sitl_stub.faults import FaultInjector
from sitl_stub.flightcontroller import make_autopilot, make_params
from sitl_stub.link import Endpoint, UdpLink
from sitl_stub.mavlink_vehicle import MavlinkVehicle
from sitl_stub.outcome import outcome_record, write_outcome
from sitl_stub.params import ParamError
from sitl_stub.scenario import Fault, Scenario, ScenarioError, build_world

log = logging.getLogger("sitl_stub")

SIM_DT_S = 0.01
"""100 Hz: the vehicle's 0.25 s velocity lag is resolved finely, and MAVSDK's 20 Hz setpoints
land within one step of their arrival."""
MAX_CATCHUP_STEPS = 25
"""When the host stalls, step at most 0.25 s of sim time per turn, then let sim time slip rather
than fast-forwarding the flight in a burst the app could not react to."""
MAX_WAIT_S = 0.05
"""Upper bound of one sleep, so signal flags and fault requests are seen promptly."""


class Camera(Protocol):
    """What the runner needs of ``sitl_stub.camera_server.CameraService``."""

    on_fault_request: Callable[[Fault], None] | None

    @property
    def url(self) -> str: ...

    def start(self) -> None: ...

    def stop(self) -> None: ...

    def on_tick(self, world: Any) -> None: ...

    def apply_fault(self, fault: Fault) -> None: ...


@dataclass(frozen=True)
class RunOptions:
    endpoint: Endpoint
    sysid: int = 1
    camera: bool = True
    camera_host: str = "127.0.0.1"
    camera_port: int = 8554
    record_path: Path | None = None
    outcome_path: Path | None = None
    log_json_path: Path | None = None
    speed: float = 1.0
    warmup_s: float = 1.0


class Runner:
    def __init__(
        self, scenario: Scenario, options: RunOptions, clock: Callable[[], float] = time.monotonic
    ) -> None:
        params = make_params(scenario.autopilot)
        try:
            params.apply_overrides(scenario.params)
        except ParamError as e:
            raise ScenarioError(f"scenario: params: {e}") from None
        self.scenario, self.options, self._clock = scenario, options, clock
        self.world = build_world(scenario)
        self.world_lock = threading.Lock()
        self.autopilot = make_autopilot(
            scenario.autopilot, self.world, params, warmup_s=options.warmup_s
        )
        self.events = EventLog(options.log_json_path, lambda: self.world.t_s)
        self.link = UdpLink(options.endpoint, seed=scenario.seed)
        self.vehicle = MavlinkVehicle(
            self.link, self.autopilot, params, options.sysid, record=self.events.record
        )
        self._fault_requests: queue.SimpleQueue[Fault] = queue.SimpleQueue()
        self.camera = self._make_camera() if options.camera and scenario.camera.enabled else None
        self.faults = FaultInjector(
            list(scenario.faults), self.autopilot, self.link, self.camera, self.events.record
        )
        self.stop_reason: str | None = None
        self._outcome_requested = False

    # -- set-up ----------------------------------------------------------------------------------
    def _make_camera(self) -> Camera:
        from sitl_stub.camera_server import CameraService  # OpenCV only when a camera is wanted

        o = self.options
        cam = CameraService(
            self.scenario,
            self.world,
            o.camera_host,
            o.camera_port,
            o.record_path,
            world_lock=self.world_lock,
        )
        cam.on_fault_request = self._fault_requests.put
        return cam

    def ready_line(self) -> str:
        cam = self.camera.url if self.camera is not None else "off"
        # camera= stays last: the benchmarks take everything after it as the URL
        return (
            f"sitl_stub ready mavlink={self.link.url} sysid={self.options.sysid}"
            f" autopilot={self.scenario.autopilot} local={self.link.local_port} camera={cam}"
        )

    def install_signal_handlers(self) -> None:
        """Main thread only. The handlers set flags; the loop acts on them."""
        signal.signal(signal.SIGINT, self._on_stop_signal)
        signal.signal(signal.SIGTERM, self._on_stop_signal)
        signal.signal(signal.SIGUSR1, lambda *_: self.request_outcome())

    def _on_stop_signal(self, signum: int, frame: FrameType | None) -> None:
        self.request_stop(f"signal {signal.Signals(signum).name}")

    def request_stop(self, reason: str) -> None:
        if self.stop_reason is None:
            self.stop_reason = reason

    def request_outcome(self) -> None:
        self._outcome_requested = True

    # -- the loop ------------------------------------------------------------------------------
    def run(self, on_ready: Callable[[str], None] | None = None) -> int:
        """Run until stopped or the scenario's time limit; always cleans up. Returns 0."""
        try:
            if self.camera is not None:
                self.camera.start()
            log.info("%s", self.ready_line())
            if on_ready is not None:
                on_ready(self.ready_line())
            self._loop()
        finally:
            self._shutdown()
        return 0

    def _loop(self) -> None:
        start = self._clock()
        speed = self.options.speed
        limit_s = self.scenario.time_limit_s
        while self.stop_reason is None:
            target_s = (self._clock() - start) * speed
            with self.world_lock:
                self.vehicle.poll(self.world.t_s)
                if self._step_until(target_s) == MAX_CATCHUP_STEPS:
                    start = self._clock() - self.world.t_s / speed  # let sim time slip
                self._publish_events()
                self.vehicle.service(self.world.t_s)
            if self._outcome_requested:
                self._outcome_requested = False
                self.write_outcome()
            if self.world.t_s >= limit_s:
                self.request_stop(f"time limit {limit_s:g} s")
                break
            next_wall = start + (self.world.t_s + SIM_DT_S) / speed
            self._wait(min(max(next_wall - self._clock(), 0.0), MAX_WAIT_S))

    def _step_until(self, target_s: float) -> int:
        steps = 0
        while self.world.t_s + SIM_DT_S <= target_s + 1e-9 and steps < MAX_CATCHUP_STEPS:
            self.faults.apply_due()
            while not self._fault_requests.empty():
                self.faults.apply(self._fault_requests.get_nowait())
            self.autopilot.step(SIM_DT_S)
            if self.camera is not None:
                self.camera.on_tick(self.world)
            steps += 1
        return steps

    def _wait(self, timeout_s: float) -> None:
        """Sleep until the timeout or a datagram arrives (so commands are answered at once)."""
        if timeout_s > 0.0:
            select.select([self.link], [], [], timeout_s)

    def _publish_events(self) -> None:
        for ev in self.autopilot.take_events():
            self._log_event(ev)
            self.vehicle.send_statustext(ev)

    def _log_event(self, ev: Event) -> None:
        level = logging.WARNING if ev.severity <= Severity.WARNING else logging.INFO
        log.log(level, "[%.2f] %s", ev.t_s, ev.text)
        self.events.record(
            ev.kind, {"text": ev.text, "mode": ev.mode, "severity": ev.severity.name}
        )

    # -- outcome and shutdown ----------------------------------------------------------------------
    def outcome(self) -> dict[str, Any]:
        ap = self.autopilot
        extra = {
            "stop_reason": self.stop_reason,
            "autopilot": {
                "sysid": self.options.sysid,
                "kind": str(self.scenario.autopilot),
                "mode": ap.mode_name,
                "landed_state": ap.landed_state().name,
                "yaw_deg": round(math.degrees(float(self.world.vehicle.yaw_rad)), 2),
                "home_ned_m": [round(float(c), 3) for c in ap.home_ned_m],
                "params": {name: ap.params.get(name) for name in ap.params},
                "setpoints": {
                    "received": ap.setpoints_received,
                    "in_offboard": ap.setpoints_in_offboard,
                    "last_t_s": round(ap.setpoint_t_s, 3)
                    if math.isfinite(ap.setpoint_t_s)
                    else None,
                },
            },
            "link": {
                "sent": self.link.sent,
                "received": self.link.received,
                "dropped": self.link.dropped,
            },
            "events": list(self.events.kept),
        }
        return outcome_record(self.world, armed=ap.armed, extra=extra)

    def write_outcome(self) -> None:
        path = self.options.outcome_path
        if path is None:
            return
        with self.world_lock:
            record = self.outcome()
        write_outcome(path, record)
        log.info("outcome written to %s: %s", path, record["outcome"])

    def _shutdown(self) -> None:
        log.info("stopping: %s", self.stop_reason or "error")
        try:
            if self.camera is not None:
                self.camera.stop()
        finally:
            try:
                self.write_outcome()
            finally:
                self.link.close()
                self.events.close()
