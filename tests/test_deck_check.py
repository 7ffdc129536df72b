"""A touchdown is claimed on the deck only where the rangefinder saw the deck."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import pytest
from test_mission import fly

from flightapp.app import build_parts
from flightapp.config import load_config
from flightapp.deck_check import (
    BELOW_DECK_M,
    EDGE_WINDOW_S,
    DeckAltitude,
    is_centred,
)
from flightapp.flightlog import read_jsonl
from flightapp.mission import Outcome
from flightapp.policy.interface import HorizontalVelocity
from sitl_stub.outcome import classify


def _surface_under(
    deck: DeckAltitude,
    times: Sequence[float],
    surface: Callable[[float], float],
    centred: Callable[[float], bool],
) -> None:
    """Readings at 20 Hz of a vehicle 1.2 m above a surface given as a function of time."""
    for t in times:
        deck.observe(t, surface(t) + 1.2, 1.2, centred(t))


def test_the_deck_altitude_is_the_surface_below_while_the_boat_is_seen() -> None:
    deck = DeckAltitude()
    assert deck.below_deck_m(0.0) is None and deck.off_deck_reason(-5.0, 0.0) is None
    for k in range(30):
        deck.observe(0.05 * k, 3.0 - 0.1 * k, 3.0 - 0.1 * k + 0.2, centred=True)  # deck -0.2 m
    deck.observe(1.5, 1.0, 2.0, centred=False)  # not with the boat off-centre or out of view
    deck.observe(1.55, 5.0, None, centred=True)  # nor without a fresh reading
    deck.observe(1.6, 9.0, 9.0, centred=True)  # nor from high above
    assert deck.deck_altitude_m == pytest.approx(-0.2)
    assert deck.below_deck_m(-1.0) == pytest.approx(0.8)
    assert is_centred(60.0, 40.0, 640) and not is_centred(70.0, 60.0, 640)  # 80 px


def test_at_rest_below_the_deck_after_a_gap_in_the_readings_is_not_on_the_deck() -> None:
    """No reading for a second after the last deck sample (a rangefinder out of range, a dropout):
    the deck samples' altitude is what the rest is judged against."""
    deck = DeckAltitude()
    for k in range(30):
        deck.observe(0.05 * k, 3.0 - 0.1 * k, 3.0 - 0.1 * k + 0.2, centred=True)  # deck -0.2 m
    assert deck.linked()
    deck.observe(2.5, -0.9, 0.1, centred=False)  # at rest, after a second without a reading
    assert not deck.linked()
    assert deck.off_deck_reason(-0.1, 2.6) is None  # at rest on the deck (sensor 0.1 m up)
    assert deck.off_deck_reason(-0.2 - BELOW_DECK_M + 0.01, 2.6) is None
    reason = deck.off_deck_reason(-1.0, 2.6)
    assert reason is not None and "0.8 m below the deck" in reason


def test_a_heaving_deck_followed_down_to_the_touchdown_is_the_deck() -> None:
    """Sea state 4, seed 4261, placement 3 (``benchmarks/mission_inprocess.py --scenario
    sea.state=4``, P): deck samples at +0.35 m until 1 m up, the detection gone below it, the deck
    falling 1 m in 3 s under the vehicle; it came to rest on the deck at -0.34 m and was
    reported 0.6 m below the deck's altitude, not on the deck."""
    deck = DeckAltitude()
    heave = lambda t: 0.35 - 0.5 * (1.0 - math.cos(math.pi * t / 3.0))  # noqa: E731  1 m in 3 s
    for k in range(77):
        t = 0.05 * k
        height = max(0.0, 1.6 - 0.5 * t)
        deck.observe(t, heave(t) + height, height, centred=t < 1.0)
    rest_t = 0.05 * 76  # 0.6 s after contact, the deck on its way back up
    below = deck.below_deck_m(heave(rest_t))
    assert below is not None and below > BELOW_DECK_M  # judged by the samples' altitude alone
    assert deck.linked()
    assert deck.off_deck_reason(heave(rest_t), rest_t) is None


def test_a_slide_off_the_deck_is_seen_without_a_centred_deck_sample() -> None:
    """The 1 m/s ``landing_target`` flight (deck_check.py): the deck under the vehicle for 3 s
    with the boat off-centre, an edge, then only the water, with a detection of the hull's side
    near the centre."""
    deck = DeckAltitude()
    times = [k * 0.05 for k in range(100)]
    _surface_under(deck, times, lambda t: -0.2 if t < 3.0 else -1.0, lambda t: t >= 3.0)
    assert deck.deck_altitude_m == pytest.approx(-1.0)  # the centred samples saw only water
    assert deck.below_deck_m(-1.0) == pytest.approx(0.0)
    reason = deck.off_deck_reason(-1.0, 5.0)
    assert reason is not None and "dropped 0.8 m" in reason and "not on the deck" in reason
    assert deck.off_deck_reason(-1.0, 3.0 + EDGE_WINDOW_S + 1.0) is None  # long ago: forgotten
    assert deck.off_deck_reason(-0.2, 5.0) is None  # at rest level with the surface it left


def test_a_step_back_up_over_the_boat_clears_the_edge() -> None:
    deck = DeckAltitude()
    times = [k * 0.05 for k in range(120)]
    _surface_under(deck, times, lambda t: -1.0 if 2.0 <= t < 4.0 else -0.2, lambda t: False)
    assert deck.edge_crossed(-0.2, 6.0) is None  # deck, water, the deck again: landed on it
    assert deck.off_deck_reason(-0.2, 6.0) is None


def test_heave_at_its_fastest_is_not_an_edge() -> None:
    """Sea state 5 in the stub: heave amplitude 1 m at 1.6 rad/s (sitl_stub/boat.py), the
    vehicle at rest in a trough 2 m below the crest it saw 2 s before."""
    deck = DeckAltitude()
    times = [k * 0.05 for k in range(138)]  # to the second trough, 1.6 t = 7/2 pi
    heave = lambda t: -0.2 + math.sin(1.6 * t)  # noqa: E731
    _surface_under(deck, times, heave, lambda t: False)
    rest = heave(times[-1])
    assert max(heave(t) for t in times[-50:]) - rest > 3 * BELOW_DECK_M
    assert deck.edge_crossed(rest, times[-1]) is None
    assert deck.off_deck_reason(rest, times[-1]) is None


class _OffTheEdge:
    """The flying controller; in the final descent (below 1.5 m) 1 m/s to starboard."""

    def __init__(self, inner: Any) -> None:
        self.inner, self.name = inner, "off the edge"

    def reset(self) -> None:
        self.inner.reset()

    def act(self, detection: Any, height_m: float | None) -> HorizontalVelocity:
        if height_m is not None and height_m < 1.45:
            return HorizontalVelocity(0.0, 1.0)
        return self.inner.act(detection, height_m)


def test_a_touchdown_in_the_water_beside_the_deck_is_not_claimed_as_landed(
    tmp_path: Path,
) -> None:
    built, _, _ = build_parts(load_config(None, {"controller.kind": "p"}))  # a Controller (act)
    result, world, _, logdir = fly(tmp_path, controller=_OffTheEdge(built))
    assert classify(world) != "touchdown_deck", "the controller was meant to miss the deck"
    assert result.outcome == Outcome.ERROR, result.reason
    assert "not on the deck" in result.reason
    events = read_jsonl(logdir / "events.jsonl")
    assert any(e.get("kind") == "result" and e["outcome"] == "error" for e in events)


def test_a_landing_on_the_deck_is_still_claimed(tmp_path: Path) -> None:
    result, world, _, _ = fly(tmp_path)
    assert classify(world) == "touchdown_deck"
    assert result.outcome == Outcome.LANDED, result.reason
