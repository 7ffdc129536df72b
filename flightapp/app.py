"""``flightapp land`` and ``flightapp check``: build every part from the config, fly, report.

Exit codes (also in the README)::

    0  landed on the deck and disarmed (land) / every check passed (check)
    1  error: the flight ended in a state the app did not choose (see the log)
    2  bad configuration or model: nothing was connected or armed
    3  aborted safely: the vehicle was handed to the autopilot (hold / return / land)
    4  refused: a preflight check failed, nothing was armed
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import signal
import sys
from collections.abc import AsyncIterator
from pathlib import Path
from typing import Any

from flightapp.config import AppConfig, ControllerKind
from flightapp.errors import ConfigError, FlightappError, ModelError, PreflightError
from flightapp.flightlog import FlightLog
from flightapp.mission import Mission, MissionResult, Outcome
from flightapp.mission_io import MonotonicClock
from flightapp.operator_link import Operator, TerminalStatus, WaitLine
from flightapp.policy.interface import Controller
from flightapp.policy.track import TargetTracker
from flightapp.safety.config import SafetyConfig
from flightapp.safety.supervisor import Supervisor
from flightapp.vehicle import MavsdkVehicle, VehicleSettings
from flightapp.video_stream import VideoStream, open_video_stream
from flightapp.vision.detector import BoatDetector
from flightapp.vision.sources import open_source

log = logging.getLogger("flightapp")

EXIT_LANDED, EXIT_ERROR, EXIT_CONFIG, EXIT_ABORTED, EXIT_REFUSED = 0, 1, 2, 3, 4
EXIT_CODES = {
    Outcome.LANDED: EXIT_LANDED,
    Outcome.ERROR: EXIT_ERROR,
    Outcome.ABORTED: EXIT_ABORTED,
    Outcome.REFUSED: EXIT_REFUSED,
}


def build_controller(cfg: AppConfig) -> Controller | TargetTracker:
    from flightapp.controllers import make_controller

    try:
        return make_controller(cfg)
    except ModelError as e:
        raise ConfigError(f"config: controller.model: {e}") from e


def build_parts(cfg: AppConfig) -> tuple[Controller | TargetTracker, BoatDetector, SafetyConfig]:
    """Everything that can be checked before touching the vehicle."""
    try:  # the parameters were checked when the config was loaded; a model file can still fail
        detector = BoatDetector(cfg.detector_params())
    except ModelError as e:
        raise ConfigError(f"config: detector.kind: {e}") from e
    safety = cfg.safety_config()
    controller = build_controller(cfg)
    log.info("controller: %s", controller.name)
    return controller, detector, safety


def describe_controller(cfg: AppConfig, controller: Controller | TargetTracker) -> dict[str, Any]:
    """For the summary: the kind and name, and for a model its file, sha256 and what it is."""
    out: dict[str, Any] = {"kind": cfg.controller.kind.value, "name": controller.name}
    if cfg.controller.kind == ControllerKind.ACTOR:
        from flightapp.policy.actor import OnnxActor, sha256_of

        model = cfg.controller.model
        out["model"] = str(model)
        out["sha256"] = sha256_of(model)
        actor = getattr(controller, "policy_actor", None) or controller
        if isinstance(actor, OnnxActor):
            training = actor.meta.raw.get("training", {})
            out["algo"] = training.get("algo")
            out["timesteps"] = training.get("timesteps")
            out["observation"] = actor.meta.layout.version
    return out


def open_flight_log(root: Path) -> FlightLog:
    """This flight's log directory under ``log.dir``, created and opened for writing; a
    ``ConfigError`` naming ``log.dir`` if it cannot be (a file in the way, no permission, a
    read-only or full disk)."""
    try:
        return FlightLog.new(root)
    except OSError as e:
        reason = e.strerror or str(e)
        where = f" ({e.filename})" if e.filename and str(e.filename) != str(root) else ""
        raise ConfigError(
            f"config: log.dir: cannot write flight logs in {root}: {reason}{where}"
        ) from e


async def fly(
    cfg: AppConfig, *, check_only: bool = False, fix_params: bool = False
) -> tuple[int, MissionResult | None]:
    """Fly (or check); ``fix_params``: set the recommended failsafe parameters first. The
    operator's video (``operator.video_port``) binds first: a port in use is exit code 2, before
    anything is built, logged or connected; it ends with the flight."""
    with open_video_stream(cfg.operator, cfg.camera) as video:
        return await _fly(cfg, video, check_only, fix_params)


async def _fly(
    cfg: AppConfig, video: VideoStream | None, check_only: bool, fix_params: bool
) -> tuple[int, MissionResult | None]:
    controller, detector, safety = build_parts(cfg)
    clock = MonotonicClock()
    flog = open_flight_log(cfg.log.dir)  # before the vehicle: a bad log.dir is exit code 2
    v = cfg.vehicle
    settings = VehicleSettings(
        v.url,
        v.system_id,
        v.component_id,
        v.autopilot.value,
        v.connect_timeout_s,
        v.command_timeout_s,
        v.target_system_id,
    )
    with flog:
        try:
            async with (
                open_source(cfg.camera) as camera,
                connected(MavsdkVehicle(settings), v.url, v.connect_timeout_s) as vehicle,
                # STATUSTEXT to the ground station; on a TTY the bar of a long wait, and the
                # live line for `land`
                Operator(vehicle.send_status_text, sys.stdout, live_line=not check_only) as op,
            ):
                supervisor = Supervisor(safety, clock.now, cfg.vehicle.autopilot.value)
                mission = Mission(
                    cfg,
                    vehicle,
                    camera,
                    detector,
                    controller,
                    supervisor,
                    flog,
                    clock,
                    operator=op,
                    video=video,
                )
                mission.fix_params = fix_params
                if check_only:
                    await mission.preflight_only()
                    return EXIT_LANDED, None
                result = await _run_cancellable(mission)
        except PreflightError as e:
            flog.event(0.0, "refused", reason=str(e))
            log.error("refused: %s", e)
            return EXIT_REFUSED, None
        except FlightappError as e:
            flog.event(0.0, "error", reason=str(e))
            log.error("%s", e)
            return EXIT_ERROR, None
        result.controller = describe_controller(cfg, controller)
        flog.write_summary(summary_of(result, flog.directory))
    if cfg.log.plots:
        with contextlib.suppress(Exception):
            from flightapp.plots import plot_flight_log

            plot_flight_log(flog.directory)
    return EXIT_CODES[result.outcome], result


@contextlib.asynccontextmanager
async def connected(
    vehicle: MavsdkVehicle, url: str, timeout_s: float
) -> AsyncIterator[MavsdkVehicle]:
    """``async with vehicle`` with the wait for the autopilot shown on a TTY: a wrong URL or
    an autopilot still booting waits up to ``vehicle.connect_timeout_s`` (30 s)."""
    async with contextlib.AsyncExitStack() as stack:
        terminal = TerminalStatus(sys.stdout)
        try:
            async with WaitLine(terminal, f"the autopilot on {url}", timeout_s):
                await stack.enter_async_context(vehicle)
        finally:
            terminal.close()
        yield vehicle


async def _run_cancellable(mission: Mission) -> MissionResult:
    """Ctrl-C / SIGTERM cancel the mission task, whose handler leaves the vehicle safe."""
    task = asyncio.current_task()
    loop = asyncio.get_running_loop()
    run = asyncio.ensure_future(mission.run())

    def on_signal(signum: int) -> None:
        # A signal cancels the mission, whose handler starts the shielded safe state. A second
        # one (``timeout`` and systemd send SIGTERM twice) must not cut that short, so once it
        # has started a signal is only logged; before that it cancels again (a cancellation can
        # be lost inside a library call, and a stop request must never be).
        if mission.safe_state_started or run.done():
            log.warning("signal %d again: still handing the vehicle over", signum)
            return
        run.cancel()

    def after_run(signum: int) -> None:
        log.warning("signal %d: the flight is over, finishing the log", signum)

    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, on_signal, sig)
    try:
        return await run
    except asyncio.CancelledError:
        if task is not None and task.cancelling():
            raise
        return mission.result
    finally:
        # Not the default handlers yet: a late signal would kill the process before the
        # summary is written (seen: a second SIGTERM 0.4 s after the first, exit -15).
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, after_run, sig)


def summary_of(result: MissionResult, directory: Path) -> dict[str, Any]:
    return {
        "outcome": result.outcome.value,
        "reason": result.reason,
        "attempts": result.attempts,
        "duration_s": round(result.duration_s, 2),
        "phases": result.phases,
        "controller": result.controller,
        "telemetry_conflicts": result.telemetry_conflicts,
        "log_dir": str(directory),
    }
