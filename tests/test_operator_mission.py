"""The mission's hooks for the operator, flown in-process (the stub's autopilot and world on a
virtual clock, as in test_mission.py): which events and ticks the operator is given, and what
the ground station would be told of them."""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import AsyncIterator, Callable
from pathlib import Path
from typing import Any

import pytest

from flightapp.app import build_parts
from flightapp.config import load_config
from flightapp.errors import PreflightError
from flightapp.flightlog import FlightLog
from flightapp.mission import Mission, Outcome
from flightapp.operator import (
    MAX_TEXT_CHARS,
    Severity,
    StatusMessage,
    StatusSample,
    deck_offset_ne_m,
    format_status_line,
    status_message,
)
from flightapp.safety.supervisor import Supervisor
from sitl_stub.inprocess import InProcessCamera, InProcessVehicle
from sitl_stub.params import ParamTable
from sitl_stub.scenario import build_world, load_scenario

pytestmark = pytest.mark.timeout(240)


async def inline(fn: Any, *args: Any) -> Any:
    return fn(*args)


class RecordingOperator:
    """Stands in for ``operator_link.Operator``: keeps what the mission hands it."""

    def __init__(self) -> None:
        self.events: list[tuple[str, dict[str, Any]]] = []
        self.lines: list[str] = []
        self.waits: list[tuple[str, float, list[str]]] = []
        """Each long wait: what, its limit, its detail when it began and when it ended."""

    @contextlib.asynccontextmanager
    async def waiting(
        self, what: str, timeout_s: float, detail: Callable[[], str]
    ) -> AsyncIterator[None]:
        seen = [detail()]
        self.waits.append((what, timeout_s, seen))
        yield
        seen.append(detail())

    def event(self, kind: str, fields: Any) -> None:
        self.events.append((kind, dict(fields)))

    def tick(
        self, now: float, phase: str, snap: Any, detection: Any, decision: Any, tracker: Any
    ) -> None:
        offset = None if detection is None else (detection.dx_px, detection.dy_px)
        deck = deck_offset_ne_m(tracker, now)
        sample = StatusSample(phase, snap.height_m, offset, deck, decision.action.value)
        self.lines.append(format_status_line(sample))

    def told(self) -> list[StatusMessage]:
        return [m for k, f in self.events if (m := status_message(k, f)) is not None]


def mission(
    tmp_path: Path, params: dict[str, float], config: dict[str, Any] | None = None
) -> tuple[Mission, RecordingOperator, FlightLog]:
    world = build_world(load_scenario(None, {"boat.north_m": 3.0, "boat.east_m": 2.0}))
    table = ParamTable()
    table.apply_overrides(params)
    vehicle = InProcessVehicle(world, table)
    camera = InProcessCamera(vehicle, fps=15.0)
    cfg = load_config(
        None,
        {
            "mission.takeoff_alt_m": 8.0,
            "mission.descent_rate_m_s": 0.5,
            "safety.search_altitude_m": 8.0,
            "safety.final_descent_height_m": 1.5,
            **(config or {}),
        },
    )
    controller, detector, safety = build_parts(cfg)
    flog = FlightLog(tmp_path / "flight")
    op = RecordingOperator()
    supervisor = Supervisor(safety, vehicle.clock.now)
    m = Mission(
        cfg, vehicle, camera, detector, controller, supervisor, flog, vehicle.clock,
        offload=inline, operator=op,  # type: ignore[arg-type]
    )  # fmt: skip
    return m, op, flog


def test_a_landing_tells_the_operator_each_phase_and_the_result(tmp_path: Path) -> None:
    m, op, flog = mission(tmp_path, {"COM_OBL_RC_ACT": 5}, {"controller.kind": "track"})
    with flog:
        result = asyncio.run(m.run())
    assert result.outcome == Outcome.LANDED, result.reason
    told = [(msg.severity, msg.text) for msg in op.told()]
    expected = [
        (Severity.INFO, "Arming"),
        (Severity.INFO, "Taking off"),
        (Severity.INFO, "Searching for the boat"),
        (Severity.INFO, "Boat in view: descending"),
        (Severity.INFO, "Touchdown"),
        (Severity.NOTICE, "Landed on the deck"),
    ]
    assert [t for t in told if t in expected] == expected
    assert all(len(text) <= MAX_TEXT_CHARS for _, text in told)
    # the terminal line had the estimator's deck while tracking
    tracking = [line for line in op.lines if line.startswith("TRACK")]
    assert tracking and any(" N " in line and " E m" in line for line in tracking)
    assert any("boat not seen" not in line for line in tracking)
    # the long waits were shown, each with what it still waited for
    waits = {what: (limit, seen) for what, limit, seen in op.waits}
    limit, seen = waits["vehicle health"]
    assert limit == 60.0 and seen[0], "the health wait names what is not ready"
    limit, seen = waits["take-off to 8 m"]
    assert seen[-1].startswith("at ") and float(seen[-1].split()[1]) >= 7.5


def test_a_refusal_before_arming_is_told_as_critical(tmp_path: Path) -> None:
    m, op, flog = mission(tmp_path, {})  # PX4's default COM_OBL_RC_ACT 0: refused
    with flog:
        result = asyncio.run(m.run())
    assert result.outcome == Outcome.REFUSED
    (last,) = op.told()[-1:]
    assert last.severity == Severity.CRITICAL
    assert last.text.startswith("Refused: failsafe COM_OBL_RC_ACT=0")
    assert not op.lines, "no control tick before arming"


def test_check_tells_its_refusal_too(tmp_path: Path) -> None:
    m, op, flog = mission(tmp_path, {})
    with flog, pytest.raises(PreflightError):
        asyncio.run(m.preflight_only())
    assert [(x.severity, x.text[:8]) for x in op.told()][-1] == (Severity.CRITICAL, "Refused:")
