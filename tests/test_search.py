"""The expanding-square search, still and drifting with a moving datum (flightapp/search.py)."""

from __future__ import annotations

import math

import pytest

from flightapp.search import ExpandingSquare

Path = list[tuple[float, float, float]]


def fly(
    square: ExpandingSquare, start: tuple[float, float], seconds: float, dt: float = 0.05
) -> Path:
    """Integrate the commanded velocity exactly (a perfect vehicle); the path, (t, n, e)."""
    n, e, t = start[0], start[1], square.t0_s
    path = [(t, n, e)]
    for _ in range(round(seconds / dt)):
        vn, ve = square.velocity_ne((n, e), t)
        n, e, t = n + vn * dt, e + ve * dt, t + dt
        path.append((t, n, e))
    return path


def corners_visited(
    path: Path,
    drift: tuple[float, float],
    t0: float,
    corners: list[tuple[float, float]],
    tol: float = 0.6,
) -> list[bool]:
    """Which of ``corners`` (in the datum's frame) the path passed within ``tol`` of (a leg ends
    half a second short of its corner)."""
    rel = [(n - drift[0] * (t - t0), e - drift[1] * (t - t0)) for t, n, e in path]
    return [any(math.dist(p, c) < tol for p in rel) for c in corners]


ENDS = [(2.0, 0.0), (2.0, 2.0), (-2.0, 2.0), (-2.0, -2.0), (4.0, -2.0)]


def test_a_still_square_flies_its_legs_outward_from_where_it_began() -> None:
    sq = ExpandingSquare((0.0, 0.0), leg_m=2.0, speed_m_s=1.0)
    assert sq.velocity_ne((0.0, 0.0)) == pytest.approx((1.0, 0.0))
    path = fly(sq, (0.0, 0.0), 19.0)
    assert all(corners_visited(path, (0.0, 0.0), 0.0, ENDS[:4]))
    speeds = {round(math.hypot(*sq.velocity_ne((n, e))), 6) for _, n, e in path[:50]}
    assert speeds == {1.0}


def test_a_drifting_square_is_the_same_square_in_the_datums_frame() -> None:
    drift = (1.5, -0.8)
    sq = ExpandingSquare((0.0, 0.0), 2.0, 1.0, drift, start_ne_m=(0.0, 0.0), t0_s=10.0)
    v = sq.velocity_ne((0.0, 0.0), 10.0)
    assert v == pytest.approx((1.0 + 1.5, -0.8)), "the drift comes on top of the leg's speed"
    path = fly(sq, (0.0, 0.0), 19.0)
    assert all(corners_visited(path, drift, 10.0, ENDS[:4]))
    # ...and not in the ground frame: a square that ignored the drift would not follow it
    still = fly(ExpandingSquare((0.0, 0.0), 2.0, 1.0, t0_s=10.0), (0.0, 0.0), 19.0)
    assert not all(corners_visited(still, drift, 10.0, ENDS[:4]))


def test_far_from_the_datum_the_first_leg_goes_to_it_and_keeps_up_with_its_drift() -> None:
    drift = (0.0, 2.0)
    sq = ExpandingSquare((10.0, 0.0), 4.0, 1.0, drift, start_ne_m=(0.0, 0.0), t0_s=0.0)
    assert sq.leg == -1
    assert sq.velocity_ne((0.0, 0.0), 0.0) == pytest.approx((1.0, 2.0))
    path = fly(sq, (0.0, 0.0), 12.0)
    reached = [t for t, n, e in path if math.dist((n, e), (10.0, 2.0 * t)) < 0.5]
    assert reached and reached[0] == pytest.approx(10.0, abs=0.6)
    assert sq.leg >= 0, "the square itself began at the datum"


def test_near_the_datum_the_square_begins_at_once() -> None:
    sq = ExpandingSquare((1.0, 0.0), 4.0, 1.0, start_ne_m=(0.0, 0.0))
    assert sq.leg == 0
    assert sq.velocity_ne((0.0, 0.0)) == pytest.approx((1.0, 0.0))


@pytest.mark.parametrize(
    "kwargs",
    [
        {"leg_m": 0.0},
        {"speed_m_s": -1.0},
        {"drift_ne_m_s": (math.nan, 0.0)},
        {"origin_ne_m": (math.inf, 0.0)},
    ],
)
def test_bad_parameters_are_refused(kwargs: dict) -> None:
    args = {"origin_ne_m": (0.0, 0.0), "leg_m": 2.0, "speed_m_s": 1.0, **kwargs}
    with pytest.raises(ValueError, match="ExpandingSquare"):
        ExpandingSquare(**args)
