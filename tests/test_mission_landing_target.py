"""``controller.kind: landing_target`` in the mission, against the in-process stub on a virtual
clock: the autopilot's precision landing flies the descent on the app's LANDING_TARGETs while no
setpoint goes out, and the supervisor's own STOP or climb takes the vehicle back."""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import Any

import pytest
from test_mission import fly

from flightapp.flightlog import read_jsonl
from flightapp.mission import Mission, Outcome
from sitl_stub.copter_modes import COPTER_PARAMS
from sitl_stub.inprocess import InProcessCamera, InProcessVehicle
from sitl_stub.outcome import classify
from sitl_stub.params import ParamTable
from sitl_stub.scenario import build_world, load_scenario

LT = {"controller.kind": "landing_target"}


def copter(plnd: int = 1) -> InProcessVehicle:
    world = build_world(load_scenario(None, {"boat.north_m": 3.0, "boat.east_m": 2.0}))
    table = ParamTable(COPTER_PARAMS, bytewise=False)
    table.apply_overrides(
        {"FS_GCS_ENABLE": 1, "MAV_GCS_SYSID": 1, "PLND_ENABLED": plnd, "PLND_TYPE": plnd}
    )
    return InProcessVehicle(world, table, autopilot="ardupilot")


@pytest.mark.parametrize("flavour", ["px4", "ardupilot"])
def test_the_autopilot_lands_on_the_deck_on_our_targets_and_no_setpoint_goes_out(
    tmp_path: Path, flavour: str
) -> None:
    vehicle = copter() if flavour == "ardupilot" else None
    sets = {**LT, "vehicle.autopilot": flavour}
    result, world, v, logdir = fly(tmp_path, config=sets, vehicle=vehicle)
    assert result.outcome == Outcome.LANDED, result.reason
    assert classify(world) == "touchdown_deck"
    assert world.touchdowns[-1].error_m < 0.5
    sent = v.landing_targets
    assert len(sent) > 20
    gaps = sorted(b - a for a, b in itertools.pairwise(sent))
    assert gaps[len(gaps) // 2] <= 0.1  # streamed at >= 10 Hz (each control tick, 20 Hz)
    events = read_jsonl(logdir / "events.jsonl")
    engaged = [e for e in events if e["kind"] == "precland" and e.get("state") == "engaged"]
    assert len(engaged) == 1
    # From the hand-over on, the autopilot flew: no setpoint was followed.
    ap = v.autopilot
    assert ap.setpoints_in_offboard > 0  # the search and acquisition were ours
    flown_after = [
        t
        for t in read_jsonl(logdir / "ticks.jsonl")
        if t["t"] > engaged[0]["t"] and t["mode"] == "OFFBOARD"
    ]
    assert not flown_after, flown_after[:3]


MOVING = {"boat.motion": "straight", "boat.speed_m_s": 0.5, "boat.heading_deg": 0.0}
WIDE = {"safety.fence_radius_m": 120.0, "safety.max_horizontal_speed_m_s": 5.0}


def test_a_moving_deck_is_not_handed_to_the_autopilot_and_the_app_lands_it(
    tmp_path: Path,
) -> None:
    """PX4's precision landing lags a moving target and, after 10 s of approach, lands where it
    is: in-process, 4 of 6 landings on a 0.5 m/s boat came down in the water 6-8 m astern
    (docs/EVALUATION.md). A deck seen moving keeps the descent the app's (``track``)."""
    result, world, _, logdir = fly(tmp_path, scenario=MOVING, config={**LT, **WIDE})
    assert result.outcome == Outcome.LANDED, result.reason
    assert classify(world) == "touchdown_deck"
    precland = [e for e in read_jsonl(logdir / "events.jsonl") if e["kind"] == "precland"]
    assert [e["state"] for e in precland] == ["declined"], precland
    assert "deck moving" in precland[0]["reason"]


def test_a_camera_blackout_in_the_precision_landing_takes_the_vehicle_back(tmp_path: Path) -> None:
    """The camera goes dark for 4 s once the precision landing flies below 5 m."""
    dark: dict[str, float] = {}

    def during(vehicle: InProcessVehicle, camera: InProcessCamera, mission: Mission) -> None:
        render = camera._renderer.render

        def maybe_dark(inputs: Any) -> Any:
            t = vehicle.world.t_s
            engaged = mission.precland is not None and mission.precland.engaged
            if engaged and "until" not in dark and vehicle.world.vehicle.pos_m[2] > -5.0:
                dark["until"] = t + 4.0
            image = render(inputs)
            return image * 0 if t < dark.get("until", -1.0) else image

        camera._renderer.render = maybe_dark  # type: ignore[method-assign]

    result, world, _, logdir = fly(tmp_path, config=LT, during=during)
    events = read_jsonl(logdir / "events.jsonl")
    states = [e.get("state") for e in events if e["kind"] == "precland"]
    assert states[:2] == ["engaged", "taken back"], states
    ticks = read_jsonl(logdir / "ticks.jsonl")
    assert any(t["rule"] in ("target", "camera") for t in ticks)
    assert classify(world) in ("touchdown_deck", "touchdown_pad", "touchdown_hull")
    assert result.outcome in (Outcome.LANDED, Outcome.ABORTED), result.reason


def test_arducopter_without_plnd_is_refused_before_arming(tmp_path: Path) -> None:
    result, _, v, _ = fly(
        tmp_path, config={**LT, "vehicle.autopilot": "ardupilot"}, vehicle=copter(0)
    )
    assert result.outcome == Outcome.REFUSED
    assert "PLND_ENABLED = 1" in result.reason
    assert not v.autopilot.armed and "arm" not in v.commands
