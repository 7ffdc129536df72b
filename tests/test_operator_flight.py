"""What a ground station sees of ``flightapp land``, flown for real: the app as a subprocess
over UDP against the stub process (the landing against both flavours, PX4 and ArduCopter),
which records every STATUSTEXT it receives (``sitl_stub.statustext``) in its outcome's event
log. Judged on those records: the operator heard the descent, the touchdown and the landing (or
the handover on a signal), and no message broke the limits (one frame of at most 50 characters
each, at most 2 in any second)."""

from __future__ import annotations

import asyncio
import signal
import time
from pathlib import Path
from typing import Any

import pytest
from conftest import StubFactory
from test_flights import (
    APP_STOP_S,
    FLAVOURS,
    descending_below,
    disarmed,
    fly,
    run_flavour,
    wait_stub,
)

from flightapp.operator import Severity
from flightapp.vehicle import MavsdkVehicle, VehicleSettings

pytestmark = pytest.mark.flight

APP_COMPID = 195
"""The app's MAVLink component id (``vehicle.component_id``: MAV_COMP_ID_ONBOARD_COMPUTER)."""


def received_from_app(snap: dict[str, Any]) -> list[dict[str, Any]]:
    return [
        e
        for e in snap["events"]
        if e["kind"] == "statustext_received" and e["compid"] == APP_COMPID
    ]


def assert_within_the_limits(texts: list[dict[str, Any]]) -> None:
    for t in texts:
        assert t["length"] <= 50, t
        assert (t["id"], t["chunk_seq"]) == (0, 0), f"split over several frames: {t}"
    wall = [t["wall_s"] for t in texts]
    for i in range(len(wall) - 2):
        assert wall[i + 2] - wall[i] >= 1.0, f"3 in a second: {texts[i : i + 3]}"


@pytest.mark.timeout(150)
@pytest.mark.parametrize("flavour", ["px4", "ardupilot"])
def test_the_ground_station_hears_the_descent_and_the_landing_within_the_limits(
    tmp_path: Path, stub_factory: StubFactory, flavour: str
) -> None:
    stub_sets, app_sets = FLAVOURS[flavour]
    stub = stub_factory(camera=True, sets=stub_sets, autopilot=flavour)
    with fly(tmp_path, stub, app_sets) as app:
        code = app.wait_exit(120)
    assert code == 0, app.output()[-3000:]
    texts = received_from_app(stub.snapshot())
    said = [(t["severity"], t["text"]) for t in texts]
    print("the ground station heard:", said)
    assert ("INFO", "Boat in view: descending") in said
    assert ("INFO", "Touchdown") in said
    assert said[-1] == ("NOTICE", "Landed on the deck"), "the result is the last word"
    assert said.index(("INFO", "Boat in view: descending")) < said.index(("INFO", "Touchdown"))
    assert_within_the_limits(texts)
    assert "\x1b[K" not in app.output(), "no terminal line when stdout is not a TTY"


@pytest.mark.timeout(150)
@pytest.mark.parametrize("flavour", run_flavour("handover heard"))
def test_a_handover_on_a_signal_reaches_the_ground_station_before_the_app_exits(
    tmp_path: Path, stub_factory: StubFactory, flavour: str
) -> None:
    """SIGINT mid-descent: the safe state (a handover) and the result are still heard, though
    the app is on its way out (it gives the last messages up to ``DRAIN_S``)."""
    stub_sets, app_sets = FLAVOURS[flavour]
    stub = stub_factory(camera=True, sets=stub_sets, autopilot=flavour)
    with fly(tmp_path, stub, app_sets) as app:
        app.wait_tick("a descent below 4 m", descending_below(4.0), 90)
        app.proc.send_signal(signal.SIGINT)
        code = app.wait_exit(APP_STOP_S)
    assert code == 3, app.output()[-3000:]
    texts = received_from_app(wait_stub(stub, "disarmed", disarmed, 60))
    said = [(t["severity"], t["text"]) for t in texts]
    print("the ground station heard:", said)
    stopping = [s for s in said if s[1].startswith("Stopping, ")]
    assert stopping and stopping[0][0] == "WARNING", said
    assert stopping[0][1].endswith(": stopped by signal"), said
    assert said[-1] == ("WARNING", "Aborted safely: stopped by signal"), said
    assert_within_the_limits(texts)


@pytest.mark.timeout(60)
async def test_the_adapter_sends_each_severity_as_itself_in_one_frame(
    stub_factory: StubFactory,
) -> None:
    """MAVSDK's StatusTextType lists MAV_SEVERITY's names in the reverse order: the adapter maps
    by name, and the stub receives what was meant."""
    stub = stub_factory()
    url = f"udpin://127.0.0.1:{stub.port}"
    async with MavsdkVehicle(VehicleSettings(url=url, connect_timeout_s=10.0)) as v:
        for s in Severity:
            await v.send_status_text(s, f"{s.name} " + "x" * (49 - len(s.name) - 1))
        deadline = time.monotonic() + 5.0
        while len(texts := received_from_app(stub.snapshot())) < len(Severity):
            assert time.monotonic() < deadline, texts
            await asyncio.sleep(0.2)
    assert [(t["severity"], t["text"].split()[0]) for t in texts] == [
        (s.name, s.name) for s in Severity
    ]
    assert all(t["length"] == 49 and t["id"] == 0 for t in texts)
