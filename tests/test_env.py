"""The landing environment on the shared world: Gymnasium contract, determinism, reward (the
paper's equation 5, case by case), the d <= 10 px <-> touchdown-on-deck mapping, both modes."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from flightapp.policy.baseline import PController, PGains
from flightapp.policy.env import EnvConfig, LandingEnv, Placement
from flightapp.policy.observation import ActionScaling
from flightapp.policy.reward import (
    LANDING_REWARD,
    LOST_D_PX,
    LOST_REWARD,
    PROGRESS_REWARD,
    max_height_paper_condition_on_deck_m,
    paper_reward,
    pixel_radius_m,
)
from sitl_stub.world import Contact


class NoisyDetector:
    """A provisional error model (the real one is flightapp.vision.error_model): 2 px noise,
    5 % dropouts, nothing when the boat's centre is out of the image."""

    latency_s = 0.0

    def simulate(
        self,
        dx_px: float,
        dy_px: float,
        visible_fraction: float,
        height_m: float,
        image_w_px: int,
        image_h_px: int,
        rng: np.random.Generator,
    ) -> tuple[float, float] | None:
        if visible_fraction <= 0 or abs(dx_px) >= image_w_px / 2 or abs(dy_px) >= image_h_px / 2:
            return None
        if rng.random() < 0.05:
            return None
        return dx_px + 2 * float(rng.standard_normal()), dy_px + 2 * float(rng.standard_normal())


# -- equation (5), case by case ------------------------------------------------------------------
def test_landing_on_the_deck_is_worth_250() -> None:
    assert paper_reward(3.0, 50.0, landed_on_deck=True) == LANDING_REWARD == 250.0


def test_a_decreasing_distance_is_worth_0_1() -> None:
    assert paper_reward(40.0, 41.0, landed_on_deck=False) == PROGRESS_REWARD == 0.1


def test_an_equal_or_growing_distance_is_worth_nothing() -> None:
    assert paper_reward(41.0, 41.0, landed_on_deck=False) == 0.0
    assert paper_reward(42.0, 41.0, landed_on_deck=False) == 0.0
    assert paper_reward(42.0, None, landed_on_deck=False) == 0.0


def test_a_lost_target_costs_10() -> None:
    assert paper_reward(LOST_D_PX, 41.0, landed_on_deck=False) == LOST_REWARD == -10.0


# -- the paper's d <= 10 px and our physical success -----------------------------------------------
def test_ten_pixels_stay_inside_the_deck_up_to_32_m() -> None:
    f = 320.0
    h_max = max_height_paper_condition_on_deck_m(f, 2.6, 2.0)
    assert h_max == pytest.approx(32.0)
    assert pixel_radius_m(10.0, h_max, f) == pytest.approx(1.0)


def _descend_vertically(env: LandingEnv, offset_m: tuple[float, float], alt_m: float) -> str:
    """Put the boat (heading north) ``offset_m`` (north, east) from below the vehicle and
    descend straight down with no horizontal command; what is touched?"""
    p = Placement(offset_m, 0.0, 0.0, world_seed=1)
    env.config = dataclasses.replace(env.config, start_altitude_m=alt_m)
    env.reset(seed=0, options={"placement": p})
    assert env.world is not None
    while env.world.contact == Contact.AIR:
        env._advance(np.array([0.0, 0.0, 0.5]))
    td = env.world.touchdowns[-1]
    return "deck" if td.on_deck else td.surface.value


@pytest.mark.parametrize("alt_m", [3.0, 8.0, 20.0])
def test_within_10_px_a_vertical_descent_lands_on_the_deck(alt_m: float) -> None:
    cfg = EnvConfig(sea_state=(0, 0), start_altitude_m=alt_m)
    env = LandingEnv(cfg, error_model=NoisyDetector())
    h = alt_m - 0.8  # camera height above the deck
    r = pixel_radius_m(10.0, h, env.camera.focal_px) * 0.99
    for north, east in ((r, 0.0), (0.0, -r), (r / math.sqrt(2), r / math.sqrt(2))):
        env.reset(seed=0, options={"placement": Placement((north, east), 0.0, 0.0, 1)})
        t = env.truth()
        assert math.hypot(t.dx_px, t.dy_px) <= 10.0
        assert _descend_vertically(env, (north, east), alt_m) == "deck"


def test_beyond_the_deck_edge_the_same_descent_misses_it() -> None:
    env = LandingEnv(EnvConfig(sea_state=(0, 0)), error_model=NoisyDetector())
    # Deck half-width 1.0 m athwartships: 1.1 m to the side is the hull, not the deck.
    assert _descend_vertically(env, (0.0, 1.1), 8.0) == "boat"  # the hull beside the deck
    assert _descend_vertically(env, (0.0, 1.5), 8.0) == "water"


# -- the Gymnasium contract ----------------------------------------------------------------------
def test_the_environment_passes_gymnasiums_checker() -> None:
    env = LandingEnv(EnvConfig(max_steps=50), error_model=NoisyDetector())
    check_env(env, skip_render_check=True)


def test_the_same_seed_gives_the_same_episode_and_another_seed_does_not() -> None:
    def rollout(seed: int) -> list[float]:
        env = LandingEnv(EnvConfig(boat_speed_m_s=(0.0, 1.0), wind_speed_m_s=(0, 4)))
        obs, _ = env.reset(seed=seed)
        rng = np.random.default_rng(0)
        out = list(obs)
        for _ in range(100):
            obs, r, term, trunc, _ = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
            out += [*obs, r]
            if term or trunc:
                break
        return out

    assert rollout(3) == rollout(3)
    assert rollout(3) != rollout(4)


def test_losing_the_boat_ends_the_episode_with_minus_10() -> None:
    env = LandingEnv(EnvConfig(max_speed_m_s=2.0), error_model=NoisyDetector())
    env.reset(seed=0, options={"placement": Placement((3.0, 3.0), 0.0, 0.0, 1)})
    for _ in range(400):
        _, r, term, trunc, info = env.step(np.array([-1.0, -1.0], np.float32))  # fly away
        if term:
            break
    assert term and not trunc and info["outcome"] == "lost" and r == LOST_REWARD


def test_the_episode_is_truncated_after_max_steps() -> None:
    env = LandingEnv(EnvConfig(max_steps=5), error_model=NoisyDetector())
    env.reset(seed=0)
    flags = [env.step(np.zeros(2, np.float32))[2:4] for _ in range(5)]
    assert flags[-1] == (False, True) and all(f == (False, False) for f in flags[:-1])


def test_phase_1_places_the_boat_at_one_position_and_phase_2_at_random() -> None:
    env = LandingEnv(EnvConfig(phase=1), error_model=NoisyDetector())
    assert {tuple(env.placement.boat_ne_m) for s in range(3) if env.reset(seed=s)} == {(2.5, -2.0)}
    env.phase = 2
    starts = {tuple(env.placement.boat_ne_m) for s in range(5) if env.reset(seed=s)}
    assert len(starts) == 5 and all(max(map(abs, p)) <= 4.0 for p in starts)


def test_descent_and_latency_ranges_are_drawn_per_episode_after_everything_else() -> None:
    plain = LandingEnv(EnvConfig(boat_speed_m_s=(0.0, 1.0)), error_model=NoisyDetector())
    cfg = EnvConfig(
        boat_speed_m_s=(0.0, 1.0), descent_range_m_s=(0.3, 1.0), extra_latency_range_s=(0.0, 0.2)
    )
    ranged = LandingEnv(cfg, error_model=NoisyDetector())
    rates, lags = set(), set()
    for seed in range(6):
        plain.reset(seed=seed)
        ranged.reset(seed=seed)
        a, b = plain.placement, ranged.placement
        assert (a.boat_ne_m, a.boat_speed_m_s, a.wind_from_deg) == (
            b.boat_ne_m,
            b.boat_speed_m_s,
            b.wind_from_deg,
        )
        assert a.descent_m_s is None and plain.descent_m_s == 0.3 and plain.latency_s == 0.0
        assert b.descent_m_s is not None and 0.3 <= b.descent_m_s <= 1.0
        assert ranged.descent_m_s == b.descent_m_s and ranged.latency_s == b.extra_latency_s
        rates.add(b.descent_m_s)
        lags.add(ranged.latency_s)
    assert len(rates) == 6 and len(lags) == 6 and max(lags) <= 0.2


def test_a_placements_descent_rate_is_flown() -> None:
    env = LandingEnv(EnvConfig(), error_model=NoisyDetector())
    p = Placement((0.0, 0.0), 0.0, 0.0, 1, descent_m_s=0.9)
    env.reset(seed=0, options={"placement": p})
    for _ in range(30):
        _, _, _, _, info = env.step(np.zeros(2, np.float32))
    assert info["pose"].vd_m_s == pytest.approx(0.9, abs=0.03)


@pytest.mark.parametrize(
    ("key", "value"),
    [
        ("descent_range_m_s", (0.0, 1.0)),
        ("descent_range_m_s", (1.0, 0.5)),
        ("descent_range_m_s", (0.5, 2.0)),
        ("extra_latency_range_s", (-0.1, 0.1)),
        ("extra_latency_range_s", (0.0, float("nan"))),
        ("extra_latency_range_s", (0.1,)),
    ],
)
def test_a_bad_range_is_refused_by_name(key: str, value: tuple[float, ...]) -> None:
    with pytest.raises(ValueError, match=f"EnvConfig.{key}"):
        EnvConfig(**{key: value})  # type: ignore[arg-type]


# -- controllers in the environment ----------------------------------------------------------------
def fly(env: LandingEnv, ctrl: PController, seed: int) -> dict[str, object]:
    ctrl.reset()
    _, info = env.reset(seed=seed)
    done = False
    while not done:
        v = ctrl.act(info["detection"], info["height_m"])
        _, _, term, trunc, info = env.step(env.action_for(v))
        done = term or trunc
    return info


def test_the_p_controller_lands_on_the_deck_in_the_fast_env() -> None:
    cfg = EnvConfig(max_speed_m_s=0.25, max_steps=2000)
    env = LandingEnv(cfg)  # the detector's measured error model
    ctrl = PController(
        PGains(0.5), ActionScaling(0.25), max_missed=cfg.max_missed, blind_below_m=1.5
    )
    results = [fly(env, ctrl, seed) for seed in range(5)]
    assert all(r["outcome"] == "deck" for r in results), results
    # Within a metre of the deck centre: the measured error model (version 2) has the real
    # detector's 0.3 m median error at 1-1.25 m, which a held command carries to the deck (seeds
    # 0-9: 0.03-0.78 m; pixels mode, docs/EVALUATION.md: 0.69 m median).
    assert all(float(r["touchdown_error_m"]) < 1.0 for r in results)  # type: ignore[arg-type]


def test_pixels_mode_renders_and_runs_the_real_detector() -> None:
    env = LandingEnv(EnvConfig(mode="pixels", max_steps=10))
    obs, info = env.reset(seed=0, options={"placement": Placement((2.0, 1.0), 0.5, 0.0, 3)})
    assert info["detection"] is not None, "the detector found the boat in the rendered frame"
    errors = []
    for _ in range(10):
        obs, _, term, trunc, info = env.step(np.zeros(2, np.float32))
        t, d = env.truth(), info["detection"]
        if d is not None:
            errors.append(math.hypot(d.dx_px - t.dx_px, d.dy_px - t.dy_px))
            assert np.sign(d.dx_px) == np.sign(t.dx_px) and np.sign(d.dy_px) == np.sign(t.dy_px)
        if term or trunc:
            break
    assert trunc and env.observation_space.contains(obs)
    # Loose on purpose: this checks the wiring, the detector's own accuracy is tested with it.
    assert len(errors) >= 8 and float(np.median(errors)) < 50.0, errors


def test_the_shaped_variant_never_pays_for_losing_the_boat_on_purpose() -> None:
    from flightapp.policy.reward import SHAPED_LOST_REWARD, shaped_reward

    assert shaped_reward(0.0, 5.0, True, 320.0, 0.0) == LANDING_REWARD
    assert shaped_reward(LOST_D_PX, 5.0, False, 320.0, 0.0) == SHAPED_LOST_REWARD
    # The worst step: the boat in a corner (d = 1.25 half-widths) and a full reversal of both
    # action axes; its discounted sum over an endless episode (gamma 0.99) is still above -50.
    worst_step = shaped_reward(400.0, 400.0, False, 320.0, 4.0)
    assert SHAPED_LOST_REWARD < worst_step / (1 - 0.99) < 0


@pytest.mark.timeout(180)
def test_the_p_controller_lands_in_pixels_mode_on_the_real_detector() -> None:
    """The CI-sized version of the pixels-mode protocol: one test of `flightapp evaluate`'s
    (seed 2026, test 0), rendered camera and the real detector all the way down."""
    from flightapp.policy.evaluation import make_baseline, run_protocol, scenario_env

    cfg = scenario_env(
        EnvConfig(max_speed_m_s=1.5, control_period_s=0.1, extra_latency_s=0.05), "paper", "pixels"
    )
    results = run_protocol(make_baseline(cfg, PGains(2.5)), cfg, tests=1, attempts=1, seed=2026)
    assert results[0]["attempts"] == 1, results
    assert results[0]["error_m"] < 1.6
