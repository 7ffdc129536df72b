"""``flightapp evaluate``'s scenarios, its worker processes (the same results for any count) and
the paper's Table I."""

from __future__ import annotations

import dataclasses
import functools
import math

import pytest

from flightapp.policy.baseline import PGains
from flightapp.policy.cli import _track_gains
from flightapp.policy.env import EnvConfig, LandingEnv
from flightapp.policy.evaluation import (
    SCENARIOS,
    TURN_RADIUS_M,
    make_baseline,
    placements,
    run_protocol,
    scenario_env,
)
from flightapp.policy.evaluation_parallel import (
    EvaluationPool,
    check_workers,
    run_protocol_parallel,
)
from flightapp.policy.evaluation_report import table_i_markdown, table_i_rows
from flightapp.policy.progress import ProgressBar
from sitl_stub.boat import BoatMotion

# The shipped actor's environment (what `evaluate` flies every controller in).
BASE = EnvConfig(max_speed_m_s=1.5, control_period_s=0.1, extra_latency_s=0.05)


# -- scenarios -----------------------------------------------------------------------------------
def test_the_scenario_names_are_stable() -> None:
    assert list(SCENARIOS) == [
        "paper",
        "boat 0.5 m/s",
        "boat 1 m/s",
        "boat 2 m/s",
        "boat 4 m/s",
        "turning boat",
        "descent 1 m/s",
    ]


def test_the_4_m_s_boat_sails_in_the_other_moving_scenarios_sea_and_wind() -> None:
    fast, two = scenario_env(BASE, "boat 4 m/s", "fast"), scenario_env(BASE, "boat 2 m/s", "fast")
    assert fast.boat_speed_m_s == (4.0, 4.0) and fast.boat_turn_radius_m == 0.0
    assert dataclasses.replace(fast, boat_speed_m_s=(2.0, 2.0)) == two  # the same otherwise


def test_the_turning_boat_sails_a_20_m_circle_at_2_m_s() -> None:
    cfg = scenario_env(BASE, "turning boat", "fast")
    assert cfg.boat_speed_m_s == (2.0, 2.0) and cfg.boat_turn_radius_m == TURN_RADIUS_M == 20.0
    env = LandingEnv(cfg)
    p = placements(cfg, 1, seed=3)[0]
    env.reset(seed=0, options={"placement": p})
    assert env.world is not None and env.world.params.boat.motion == BoatMotion.CIRCLE
    start, t0_s = env.world.boat_pose(), env.world.t_s
    for _ in range(100):  # 10 s of hovering: the boat turns by v/r·t = 1 rad to starboard
        env.step_velocity((0.0, 0.0, 0.0))
    end = env.world.boat_pose()
    turned = math.remainder(end.heading_rad - start.heading_rad, 2 * math.pi)
    assert turned == pytest.approx(2.0 / 20.0 * (env.world.t_s - t0_s), rel=1e-6)
    assert turned == pytest.approx(1.0, abs=0.01)
    chord = math.hypot(end.north_m - start.north_m, end.east_m - start.east_m)
    assert chord == pytest.approx(2 * 20.0 * math.sin(turned / 2), rel=1e-3)


def test_a_straight_course_stays_straight() -> None:
    env = LandingEnv(scenario_env(BASE, "boat 2 m/s", "fast"))
    env.reset(seed=0, options={"placement": placements(env.config, 1, seed=3)[0]})
    assert env.world is not None and env.world.params.boat.motion == BoatMotion.STRAIGHT


def test_a_non_finite_turn_radius_is_refused_naming_the_field() -> None:
    with pytest.raises(ValueError, match="boat_turn_radius_m"):
        EnvConfig(boat_turn_radius_m=math.inf)


def test_descent_1_m_s_sets_the_descent_of_every_controller() -> None:
    cfg = scenario_env(BASE, "descent 1 m/s", "fast")
    assert cfg.descent_m_s == 1.0 and cfg.boat_speed_m_s == (0.0, 0.0)
    assert cfg.sea_state == scenario_env(BASE, "paper", "fast").sea_state
    assert _track_gains(cfg, {}).descent_m_s == 1.0  # the tracking controller's, in its cone
    assert scenario_env(BASE, "paper", "fast").descent_m_s == BASE.descent_m_s == 0.3


def test_at_1_m_s_the_p_controller_lands_in_about_a_third_of_the_time() -> None:
    cfg = scenario_env(BASE, "descent 1 m/s", "fast")
    (r,) = run_protocol(make_baseline(cfg, PGains(2.5)), cfg, tests=1, attempts=1, seed=1000)
    assert r["attempts"] == 1, r
    assert 8.0 < r["time_s"] < 12.0  # 9.2 m to the deck at 1 m/s, plus the acquisition


# -- worker processes ----------------------------------------------------------------------------
@pytest.mark.timeout(120)
def test_two_workers_give_the_serial_run_test_by_test() -> None:
    """Every test's seeds come from the run's seed and its index, so the process that flies it
    does not matter: the per-test outcomes of 1 and 2 workers are identical, also for a second
    run on the same workers (each rebuilds its environment and controller for it)."""
    runs = []
    for scenario, seed in (("boat 2 m/s", 1000), ("turning boat", 1001)):
        cfg = scenario_env(BASE, scenario, "fast")  # the P-controller needs retries at 2 m/s
        runs.append((functools.partial(make_baseline, cfg, PGains(2.5)), cfg, seed))
    serial = [run_protocol_parallel(m, c, tests=4, attempts=2, seed=s) for m, c, s in runs]
    seen: list[int] = []
    with EvaluationPool(2) as pool:
        parallel = [
            pool.run(m, c, tests=4, attempts=2, seed=s, on_test=lambda d: seen.append(len(d)))
            for m, c, s in runs
        ]
    assert parallel == serial
    assert [r["test"] for r in parallel[0]] == [0, 1, 2, 3]
    assert any(r["attempts"] != 1 for r in serial[0])  # retries were compared too
    assert seen == [1, 2, 3, 4, 1, 2, 3, 4]  # on_test after every finished test


@pytest.mark.parametrize("bad", [0, -1, 1.5, True])
def test_a_worker_count_below_one_or_not_whole_is_refused(bad: object) -> None:
    with pytest.raises(ValueError, match="workers"):
        check_workers(bad)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="workers"):
        EvaluationPool(bad)  # type: ignore[arg-type]


def test_the_plain_progress_line_counts_tests_and_gives_an_eta() -> None:
    bar = ProgressBar(10, "paper / track", enabled=False)
    bar.update(4)
    assert bar.line().startswith("  paper / track: 4/10 tests") and "ETA" in bar.line()


# -- Table I -------------------------------------------------------------------------------------
PAPER_TABLE_I = {"tests": 100, "table_i": {"0": 15, "1": 75, "2": 2, "3": 2, "4": 1, "6": 1}}
"""The seed paper's Table I as counts (its absolute %, of 100 tests). Its rows add up to 96
tests and 81 landings, not the 100 and 85 % its text says."""


def test_table_i_reproduces_the_papers_relative_column_and_adds_the_share_of_landings() -> None:
    rows = {r["attempts"]: r for r in table_i_rows(PAPER_TABLE_I)}
    # The paper's "relative %" column: 0 %, 100 %, 50 %, 33.33 %, 25 %, 16.66 % (100/attempts).
    assert [round(rows[k]["paper_relative_pct"], 2) for k in (0, 1, 2, 3, 4, 6)] == [
        0.0,
        100.0,
        50.0,
        33.33,
        25.0,
        16.67,
    ]
    assert [rows[k]["absolute_pct"] for k in (0, 1, 2)] == [15.0, 75.0, 2.0]
    # The share of the table's 81 landings: 75 of them on the first attempt.
    assert rows[0]["of_landings_pct"] is None
    assert rows[1]["of_landings_pct"] == pytest.approx(100 * 75 / 81)
    assert sum(r["of_landings_pct"] or 0 for r in rows.values()) == pytest.approx(100.0)


def test_table_i_markdown_labels_the_papers_column_as_100_over_attempts() -> None:
    md = table_i_markdown({"tests": 20, "table_i": {"0": 2, "1": 16, "2": 2}})
    assert "paper's relative % (100/attempts)" in md.splitlines()[0]
    assert "| 2 | 2 | 10 | 11 | 50.00 |" in md  # 2 of 20 tests, 2 of 18 landings
    assert "| 0 | 2 | 10 | – | 0.00 |" in md
