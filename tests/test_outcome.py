"""The outcome record judges the flight on ground truth."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from sitl_stub.boat import BoatParams, initial_boat
from sitl_stub.outcome import classify, outcome_record, write_outcome
from sitl_stub.scenario import build_world, load_scenario
from sitl_stub.vehicle import initial_vehicle
from sitl_stub.world import World, WorldParams


def descend_at(offset_n: float, offset_e: float) -> World:
    params = WorldParams(boat=BoatParams(sea_state=0))
    w = World(
        params,
        initial_vehicle((20.0 + offset_n, offset_e, -5.0)),
        initial_boat(params.boat, 20.0, 0.0, 0.0),
    )
    for _ in range(800):
        w.step(0.01, np.array([0.0, 0.0, 1.0]), None, True)
    return w


@pytest.mark.parametrize(
    ("offset", "expected"),
    [((0.3, 0.2), "touchdown_deck"), ((-3.0, 0.0), "touchdown_hull"), ((0.0, 6.0), "ditched")],
)
def test_where_the_vehicle_came_down_decides_the_outcome(
    offset: tuple[float, float], expected: str
) -> None:
    assert classify(descend_at(*offset)) == expected


def test_a_vehicle_still_on_the_pad_never_flew_and_one_in_the_air_is_airborne() -> None:
    w = build_world(load_scenario(None))
    assert classify(w) == "never_flew"
    for _ in range(200):
        w.step(0.01, np.array([0.0, 0.0, -1.0]), None, True)
    assert classify(w) == "airborne"


def test_record_carries_the_touchdown_and_the_track_and_is_written_whole(tmp_path: Path) -> None:
    w = descend_at(0.3, 0.2)
    rec = outcome_record(w, armed=False)
    assert rec["final_touchdown"]["error_m"] == pytest.approx(np.hypot(0.3, 0.2), abs=0.01)
    assert rec["final_touchdown"]["on_deck"] is True
    assert len(rec["track"]) >= 70  # 10 Hz over 8 s
    path = tmp_path / "sub" / "outcome.json"
    write_outcome(path, rec)
    assert json.loads(path.read_text())["outcome"] == "touchdown_deck"
    assert list(path.parent.iterdir()) == [path], "no temporary file is left behind"
