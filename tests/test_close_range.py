"""The deck follower below the detector's range (flightapp/vision/close_range.py)."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import cv2
import numpy as np

from flightapp.vision.close_range import DeckFollower, FollowingDetector
from flightapp.vision.detection import Detection
from flightapp.vision.detector import DetectorTrace

W, H = 640, 480


def textured_plane(seed: int = 0, size: int = 1600) -> np.ndarray:
    """A deck-like plane: blotches and edges at several scales (BGR)."""
    rng = np.random.default_rng(seed)
    base = rng.normal(128, 40, (size // 16, size // 16)).clip(0, 255).astype(np.uint8)
    img = cv2.resize(base, (size, size), interpolation=cv2.INTER_CUBIC)
    for _ in range(120):
        x, y = (int(v) for v in rng.integers(0, size, 2))
        cv2.rectangle(
            img, (x, y), (x + int(rng.integers(10, 60)), y + 8), int(rng.integers(0, 255)), -1
        )
    return cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)


def view(
    plane: np.ndarray, zoom: float, angle_deg: float, centre: tuple[float, float]
) -> np.ndarray:
    """The camera's frame: the plane point ``centre`` at the image centre, scaled by ``zoom``."""
    m = cv2.getRotationMatrix2D(centre, angle_deg, zoom)
    m[:, 2] += (W / 2 - centre[0], H / 2 - centre[1])
    return cv2.warpAffine(plane, m, (W, H), flags=cv2.INTER_LINEAR)


def project(point: tuple[float, float], zoom: float, angle_deg: float, centre: tuple[float, float]):
    m = cv2.getRotationMatrix2D(centre, angle_deg, zoom)
    m[:, 2] += (W / 2 - centre[0], H / 2 - centre[1])
    return m @ np.array([point[0], point[1], 1.0])


def test_the_follower_carries_a_point_of_the_plane_through_zoom_shift_and_turn() -> None:
    plane = textured_plane()
    deck = (820.0, 790.0)  # the plane point followed (not the image centre)
    frames = [(1.01**i, 0.3 * i, (800.0 + 1.5 * i, 800.0 - i)) for i in range(60)]
    f = DeckFollower()
    z0, a0, c0 = frames[0]
    f.start(view(plane, z0, a0, c0), tuple(project(deck, z0, a0, c0)), 150.0)
    worst = 0.0
    for z, a, c in frames[1:]:
        got = f.follow(view(plane, z, a, c))
        assert got is not None
        worst = max(worst, float(np.hypot(*(np.array(got) - project(deck, z, a, c)))))
    assert worst < 2.0, worst  # full-frame pixels, after a zoom of 1.8 and 18 degrees of turn


def test_a_featureless_view_loses_the_follower() -> None:
    plane = textured_plane()
    f = DeckFollower()
    f.start(view(plane, 1.0, 0.0, (800.0, 800.0)), (320.0, 240.0), 150.0)
    assert f.follow(np.full((H, W, 3), 90, np.uint8)) is None
    assert not f.active


class _Scripted:
    """A detector that answers what it is told, frame by frame: a centre, with the boat's
    outline 200 × 150 px around it (clear of the border), or ``cut`` (reaching the border)."""

    def __init__(
        self, answers: list[tuple[float, float] | None], area_px: float, cut: frozenset[int]
    ) -> None:
        self.answers, self.area_px, self.cut, self.i = answers, area_px, cut, 0
        self.last_trace = DetectorTrace()

    def reset(self) -> None:
        self.i = 0

    def detect(self, image: np.ndarray) -> Detection | None:
        self.last_trace = DetectorTrace()
        a = self.answers[self.i]
        cut = self.i in self.cut
        self.i += 1
        if a is None:
            self.last_trace.reason = "no boat"
            return None
        x0, y0, x1, y1 = (
            (0, 0, W - 1, a[1] + 75) if cut else (a[0] - 100, a[1] - 75, a[0] + 100, a[1] + 75)
        )
        outline = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], np.int32)
        return Detection(a[0] - W / 2, a[1] - H / 2, self.area_px, 0.9, W, H, outline_px=outline)


def _descent(n: int) -> tuple[np.ndarray, list[tuple[float, float, tuple[float, float]]]]:
    return textured_plane(1), [(1.015**i, 0.0, (800.0 + i, 800.0)) for i in range(n)]


def test_silences_are_filled_and_a_far_answer_is_replaced_by_the_followed_deck() -> None:
    """Detections of the whole boat for 10 frames, then none for 20 (filled), then one 90 px
    off the deck with the boat cut by the frame (the visible part's centre: the followed deck
    is the answer), then one of the whole boat on it again (passes through)."""
    plane, frames = _descent(32)
    deck = (830.0, 780.0)
    truth = [tuple(project(deck, z, a, c)) for z, a, c in frames]
    answers: list[tuple[float, float] | None] = [*truth[:10], *[None] * 20]
    answers += [(truth[30][0] + 90.0, truth[30][1]), truth[31]]
    det = FollowingDetector(_Scripted(answers, area_px=0.4 * W * H, cut=frozenset({30})))
    got = [det.detect(view(plane, z, a, c)) for z, a, c in frames]
    assert all(g is not None for g in got)
    errs = [
        math.hypot(g.dx_px + W / 2 - t[0], g.dy_px + H / 2 - t[1])
        for g, t in zip(got, truth, strict=True)
    ]
    assert max(errs[10:30]) < 2.0, errs
    assert errs[30] < 2.0 and det.vetoed == 1 and det.followed == 21
    assert errs[31] < 2.0  # the whole boat on the deck again: passed through (not followed)
    assert got[20] is not None and got[20].area_px > 0.4 * W * H  # it grew with the zoom


def test_a_small_boat_far_below_is_not_followed_and_following_ends_in_time() -> None:
    plane = textured_plane(1)
    frames = [(1.005**i, 0.0, (800.0, 800.0)) for i in range(160)]  # straight down
    far = FollowingDetector(
        _Scripted([(320.0, 240.0), *[None] * 5], area_px=0.02 * W * H, cut=frozenset())
    )
    assert [far.detect(view(plane, *frames[i])) is None for i in range(6)] == [False] + [True] * 5
    near = FollowingDetector(
        _Scripted([(320.0, 240.0), *[None] * 159], area_px=0.4 * W * H, cut=frozenset()),
        fps=30.0,
    )
    answers = [near.detect(view(plane, *frames[i])) for i in range(160)]
    # max_follow_s = 4 s at 30 fps: 120 frames after the detection, then nothing
    assert all(a is not None for a in answers[:121]) and all(a is None for a in answers[121:])


def test_on_a_rendered_descent_the_follower_finds_the_deck_where_the_detector_is_silent() -> None:
    """One descent of ``benchmarks/bench_close_range.py`` (seed 880004, original look): one of
    the seeds the follower was written on, where it holds (on the held-out seeds of
    docs/DETECTOR.md, "Close range", about half the frames are found): below 1.2 m the hybrid
    finds the deck on almost no frame, the follower within 0.15 m on most."""
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks"))
    from bench_close_range import descent

    rows = [r for r in descent(880004, "original", "hybrid") if 0.45 <= r["h"] < 1.2]
    assert len(rows) > 30
    assert sum(r["alone"] is not None and r["alone"] <= 0.15 for r in rows) < 0.1 * len(rows)
    found = sum(r["following"] is not None and r["following"] <= 0.15 for r in rows)
    assert found >= 0.8 * len(rows), (found, len(rows))
