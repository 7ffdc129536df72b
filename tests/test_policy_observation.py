"""The one observation builder and action scaling: layouts, round trips, dropouts."""

from __future__ import annotations

import numpy as np
import pytest

from flightapp.policy.interface import HorizontalVelocity
from flightapp.policy.observation import (
    LAYOUTS,
    ActionScaling,
    ObservationBuilder,
    get_layout,
)
from flightapp.vision.detection import Detection


def det(dx: float, dy: float, w: int = 640, h: int = 480) -> Detection:
    return Detection(dx, dy, 100.0, 1.0, w, h)


def test_v1_is_the_papers_four_values_and_v2_adds_the_height() -> None:
    assert LAYOUTS["v1"].fields == ("dx_n", "dy_n", "last_forward", "last_right")
    assert LAYOUTS["v2"].dim == 5 and LAYOUTS["v2"].fields[-1] == "height_n"
    with pytest.raises(ValueError, match="unknown observation layout 'v9'"):
        get_layout("v9")


def test_offsets_are_normalised_by_half_the_width_and_carry_the_last_action() -> None:
    b = ObservationBuilder(get_layout("v2"), 640, 480)
    obs = b.observe(det(160.0, -80.0), height_m=5.0)
    assert obs is not None and obs.dtype == np.float32
    np.testing.assert_allclose(obs, [0.5, -0.25, 0.0, 0.0, 0.5])
    b.record_action(np.array([0.3, -2.0]))
    obs = b.observe(det(0.0, 0.0), height_m=None)
    assert obs is not None
    np.testing.assert_allclose(obs, [0.0, 0.0, 0.3, -1.0, 0.0], atol=1e-7)


def test_action_to_velocity_and_back_is_the_identity_within_the_scale() -> None:
    scaling = ActionScaling(0.25)
    rng = np.random.default_rng(0)
    for a in rng.uniform(-1, 1, size=(200, 2)).astype(np.float32):
        v = scaling.to_velocity(a)
        assert abs(v.forward_m_s) <= 0.25 and abs(v.right_m_s) <= 0.25
        np.testing.assert_allclose(scaling.to_action(v), a, atol=1e-6)
    assert scaling.to_velocity((3.0, -3.0)) == HorizontalVelocity(0.25, -0.25)
    with pytest.raises(ValueError, match="max_speed_m_s"):
        ActionScaling(float("nan"))


def test_a_short_dropout_holds_the_offsets_and_a_long_one_loses_the_boat() -> None:
    b = ObservationBuilder(get_layout("v1"), 640, 480, max_missed=2)
    assert b.observe(None, 5.0) is None, "nothing seen yet: lost"
    first = b.observe(det(32.0, 32.0), 5.0)
    assert first is not None and b.fresh
    held = b.observe(None, 5.0)
    assert held is not None and not b.fresh
    np.testing.assert_array_equal(held, first)
    assert b.observe(None, 5.0) is not None
    assert b.observe(None, 5.0) is None, "a third miss in a row is more than max_missed"


def test_below_the_blind_height_misses_never_lose_the_boat() -> None:
    b = ObservationBuilder(get_layout("v1"), 640, 480, max_missed=0, blind_below_m=1.5)
    assert b.observe(det(10.0, 0.0), 3.0) is not None
    assert b.observe(None, 2.0) is None, "above the blind height one miss is lost"
    b.reset()
    assert b.observe(det(10.0, 0.0), 1.4) is not None
    assert all(b.observe(None, 1.0) is not None for _ in range(50))


def test_a_detection_from_another_image_size_is_refused() -> None:
    b = ObservationBuilder(get_layout("v1"), 640, 480)
    with pytest.raises(ValueError, match="320x240"):
        b.observe(det(1.0, 1.0, 320, 240), 5.0)


def test_observations_stay_inside_the_bounds() -> None:
    b = ObservationBuilder(get_layout("v2"), 640, 480)
    obs = b.observe(det(1e4, -1e4), 1e3)
    assert obs is not None
    assert np.all(obs >= b.low) and np.all(obs <= b.high)


def test_incremental_actions_change_the_command_by_at_most_max_delta() -> None:
    scaling = ActionScaling(1.5, max_delta=0.1)
    last = np.array([0.5, -0.95], np.float32)
    np.testing.assert_allclose(scaling.command(np.array([1.0, -1.0]), last), [0.6, -1.0])
    np.testing.assert_allclose(scaling.command(np.array([-0.5, 0.2]), last), [0.45, -0.93])
    # to_action inverts it for any velocity one step can reach ...
    v = HorizontalVelocity(0.8, -1.3)
    a = scaling.to_action(v, last)
    back = scaling.to_velocity(scaling.command(a, last))
    assert back.forward_m_s == pytest.approx(0.8, abs=1e-6)
    assert back.right_m_s == pytest.approx(-1.3, abs=1e-6)
    # ... and saturates towards one it cannot.
    far = scaling.to_action(HorizontalVelocity(-1.5, 0.0), last)
    np.testing.assert_allclose(far, [-1.0, 1.0])
    with pytest.raises(ValueError, match="last command"):
        scaling.to_action(v)
