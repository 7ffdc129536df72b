"""``flightapp evaluate``'s scenarios, its worker processes (the same results for any count) and
the paper's Table I."""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import math
from pathlib import Path

import numpy as np
import pytest

from flightapp.policy.baseline import PGains
from flightapp.policy.cli import _track_gains
from flightapp.policy.env import EnvConfig, LandingEnv
from flightapp.policy.evaluation import (
    BOAT_ACCEL_M_S2,
    CHANGING_SPEED_M_S,
    SCENARIOS,
    TURN_RADIUS_M,
    make_baseline,
    override_scenario,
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
        "boat changing speed",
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
    """The scenario's descent rate reaches the P-controller: each landing takes about 9.5 s
    (9.2 m at 1 m/s, plus the acquisition), not the 31 s of 0.3 m/s. Few land at this rate
    under the 2026-12-25 error model (1 of 10 first attempts on the first ten placements of
    seed 1000, 4 of 10 under the previous one), so 20 placements are flown and the time is
    checked on every landing."""
    cfg = scenario_env(BASE, "descent 1 m/s", "fast")
    rs = run_protocol(make_baseline(cfg, PGains(2.5)), cfg, tests=20, attempts=1, seed=1000)
    times = [r["time_s"] for r in rs if r["attempts"] == 1]
    assert times, rs
    assert all(8.0 < t < 12.0 for t in times), times


def test_the_changing_boat_changes_speed_within_its_range_at_its_acceleration_limit() -> None:
    """Hovering through a 31 s descent's worth of time over the changing boat: its speed stays
    in 0.5–3 m/s, never changes faster than 0.3 m/s² and really changes (by more than a third
    of the range), and the deck's velocity (what the camera and the filter see) follows it."""
    cfg = scenario_env(BASE, "boat changing speed", "fast")
    assert cfg.boat_speed_m_s == CHANGING_SPEED_M_S == (0.5, 3.0)
    assert cfg.boat_accel_m_s2 == BOAT_ACCEL_M_S2 == 0.3
    env = LandingEnv(cfg)
    for p in placements(cfg, 3, seed=1000):
        assert p.boat_speed_profile and CHANGING_SPEED_M_S[0] <= p.boat_speed_m_s <= 3.0
        env.reset(seed=0, options={"placement": p})
        assert env.world is not None and env.world.params.boat.motion == BoatMotion.STRAIGHT
        speeds, times = [], []
        for _ in range(310):
            env.step_velocity((0.0, 0.0, 0.0))
            speeds.append(env.world.boat.speed_m_s)
            times.append(env.world.t_s)
            deck = env.world.boat_pose().vel_ned_m_s[:2]
            assert math.hypot(*deck) == pytest.approx(speeds[-1])
        v = np.array(speeds)
        assert v.min() >= 0.5 - 1e-9 and v.max() <= 3.0 + 1e-9
        assert v.max() - v.min() > 2.5 / 3
        assert np.max(np.abs(np.diff(v) / np.diff(times))) <= 0.3 + 1e-6


def test_the_other_scenarios_placements_do_not_change_speed() -> None:
    for name in ("paper", "boat 2 m/s", "turning boat"):
        cfg = scenario_env(BASE, name, "fast")
        assert cfg.boat_speed_change_s == 0.0
        assert all(p.boat_speed_profile == () for p in placements(cfg, 5, seed=1))


# -- --set overrides -----------------------------------------------------------------------------
def test_set_overrides_change_the_environment_as_asked() -> None:
    sets = {
        "boat_speed_m_s": 1.5,
        "boat_heading_deg": 90,
        "boat_turn_radius_m": -30.0,
        "sea_state": 4,
        "wind_speed_m_s": 8,
        "gust_sigma_m_s": 1.2,
        "descent_m_s": 0.7,
        "extra_latency_s": 0.2,
    }
    cfg = scenario_env(BASE, "paper", "fast", overrides=sets)
    assert cfg.boat_speed_m_s == (1.5, 1.5) and cfg.boat_turn_radius_m == -30.0
    assert cfg.sea_state == (4, 4) and cfg.wind_speed_m_s == (8, 8)
    assert cfg.gust_sigma_m_s == 1.2 and cfg.descent_m_s == 0.7
    assert cfg.extra_latency_s == 0.2 and cfg.boat_heading_deg == 90
    assert _track_gains(cfg, {}).descent_m_s == 0.7
    env = LandingEnv(cfg)
    assert env.latency_s == pytest.approx(env.error_model.latency_s + 0.2)
    fixed, drawn = placements(cfg, 4, seed=5), placements(scenario_env(BASE, "paper", "fast"), 4, 5)
    assert {p.boat_heading_rad for p in fixed} == {math.radians(90)}
    assert [p.boat_ne_m for p in fixed] == [p.boat_ne_m for p in drawn]  # only the heading
    env.reset(seed=0, options={"placement": fixed[0]})
    assert env.world is not None
    boat = env.world.params.boat
    assert boat.motion == BoatMotion.CIRCLE and boat.sea_state == 4
    assert boat.turn_rate_rad_s == pytest.approx(-1.5 / 30.0)  # to port
    assert env.world.params.wind.speed_m_s == 8
    # Overrides of the changing boat: its range and acceleration.
    cfg = scenario_env(
        BASE,
        "boat changing speed",
        "fast",
        overrides={"boat_speed_max_m_s": 2.0, "boat_accel_m_s2": 0.1},
    )
    assert cfg.boat_speed_m_s == (0.5, 2.0) and cfg.boat_accel_m_s2 == 0.1
    p = placements(cfg, 1, seed=5)[0]
    assert all(0.5 <= v <= 2.0 for _, v in p.boat_speed_profile)
    # boat_speed_max_m_s alone makes any scenario's boat change speed, at the standard limit.
    paper = scenario_env(BASE, "paper", "fast", overrides={"boat_speed_max_m_s": 1.0})
    assert paper.boat_speed_m_s == (0.0, 1.0) and paper.boat_accel_m_s2 == BOAT_ACCEL_M_S2
    assert paper.sea_state == (1, 1) and paper.boat_speed_change_s > 0
    # A fixed speed on the changing scenario: the boat holds it.
    held = scenario_env(BASE, "boat changing speed", "fast", overrides={"boat_speed_max_m_s": None})
    assert held.boat_speed_change_s == 0.0 and held.boat_speed_m_s == (0.5, 0.5)


@pytest.mark.parametrize(
    ("sets", "names"),
    [
        ({"boat_sped_m_s": 1.0}, ["boat_sped_m_s", "not a scenario key", "boat_speed_m_s"]),
        ({"wind_speed_m_s": "strong"}, ["wind_speed_m_s", "'strong'", "a number ≥ 0"]),
        ({"wind_speed_m_s": -1}, ["wind_speed_m_s", "-1", "≥ 0"]),
        ({"sea_state": 2.5}, ["sea_state", "2.5", "whole"]),
        ({"sea_state": 9}, ["sea_state", "9", "≤ 5"]),
        ({"descent_m_s": 0}, ["descent_m_s", "0", "> 0"]),
        ({"boat_heading_deg": float("nan")}, ["boat_heading_deg", "nan"]),
        ({"extra_latency_s": True}, ["extra_latency_s", "True", "a number"]),
        ({"boat_speed_m_s": 4.0}, ["boat_speed_max_m_s", "3.0", "boat_speed_m_s"]),
    ],
)
def test_a_bad_set_names_the_key_the_value_and_what_was_expected(
    sets: dict[str, object], names: list[str]
) -> None:
    with pytest.raises(ValueError) as e:
        override_scenario(SCENARIOS["boat changing speed"], sets)
    assert str(e.value).startswith("--set ")
    for name in names:
        assert name in str(e.value)


def _evaluate_args(*extra: str) -> tuple[argparse.ArgumentParser, argparse.Namespace]:
    from flightapp.policy import cli

    root = Path(__file__).resolve().parents[1]
    parser = argparse.ArgumentParser(prog="flightapp")
    cli.add_parsers(parser.add_subparsers(dest="command", required=True))
    return parser, parser.parse_args(
        [
            *("evaluate", "--model", str(root / "models/actor.onnx")),
            *("--baseline", str(root / "configs/baseline.yaml")),
            *extra,
        ]
    )


def test_evaluate_set_is_recorded_in_the_json_and_the_tables(tmp_path: Path) -> None:
    from flightapp.policy import cli

    out, md = tmp_path / "eval.json", tmp_path / "eval.md"
    _, args = _evaluate_args(
        *("--mode", "fast", "--tests", "1", "--attempts", "1", "--controller", "p"),
        *("--scenario", "paper", "--set", "wind_speed_m_s=8", "--set", "boat_heading_deg=45"),
        *("--set", "extra_latency_s=null"),
        *("--out", str(out), "--markdown", str(md)),
    )
    assert cli.run(args) == cli.EXIT_OK
    report = json.loads(out.read_text())
    assert report["overrides"] == {
        "wind_speed_m_s": 8,
        "boat_heading_deg": 45,
        "extra_latency_s": None,
    }
    result = report["results"]["paper / p-controller"]
    assert result["summary"]["tests"] == 1
    assert result["scenario"]["wind_speed_m_s"] == 8 and result["scenario"]["sea_state"] == 1
    assert (
        "overrides (every scenario): `wind_speed_m_s=8`, `boat_heading_deg=45`, "
        "`extra_latency_s=null`" in md.read_text().splitlines()[0]
    )


@pytest.mark.parametrize(
    ("sets", "names"),
    [
        (["--set", "gust=1"], ["--set gust", "not a scenario key"]),
        (["--set", "sea_state=rough"], ["--set sea_state", "'rough'"]),
        (["--set", "descent_m_s"], ["--set 'descent_m_s'", "KEY=VALUE"]),
        (["--set", "descent_m_s=[1"], ["--set descent_m_s", "'[1'", "YAML"]),
    ],
)
def test_evaluate_refuses_a_bad_set_with_exit_2_before_flying(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], sets: list[str], names: list[str]
) -> None:
    from flightapp.policy import cli

    out = tmp_path / "eval.json"
    _, args = _evaluate_args("--mode", "fast", "--tests", "1", "--out", str(out), *sets)
    assert cli.run(args) == cli.EXIT_USAGE
    err = capsys.readouterr().err
    assert err.startswith("flightapp evaluate: ")
    for name in names:
        assert name in err
    assert not out.exists()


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


@pytest.mark.timeout(120)
def test_overrides_and_the_changing_boat_give_the_same_results_for_any_worker_count() -> None:
    sets = {"wind_speed_m_s": 6.0, "boat_heading_deg": 30.0, "extra_latency_s": 0.1}
    cfg = scenario_env(BASE, "boat changing speed", "fast", overrides=sets)
    make = functools.partial(make_baseline, cfg, PGains(2.5))
    serial = run_protocol_parallel(make, cfg, tests=3, attempts=2, seed=1000)
    with EvaluationPool(2) as pool:
        parallel = pool.run(make, cfg, tests=3, attempts=2, seed=1000)
    assert parallel == serial
    plain = scenario_env(BASE, "boat changing speed", "fast")
    other = run_protocol_parallel(
        functools.partial(make_baseline, plain, PGains(2.5)), plain, tests=3, attempts=2, seed=1000
    )
    assert other != serial  # the overrides were flown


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


def test_evaluate_flies_the_p_controller_land_flies_from_the_app_config(tmp_path: Path) -> None:
    """Without ``--baseline`` the p-controller row is ``controllers.make_p_controller`` of
    ``--config`` (its gain, limit and control rate), the controller ``land`` would fly."""
    from flightapp.policy import cli

    app = tmp_path / "app.yaml"
    app.write_text(
        "controller: {p_gain_per_s: 1.2, max_speed_m_s: 0.4}\nmission: {control_rate_hz: 25}\n"
    )
    out = tmp_path / "eval.json"
    parser, args = _evaluate_args(
        *("--config", str(app), "--mode", "fast", "--tests", "1", "--attempts", "1"),
        *("--controller", "p", "--scenario", "paper", "--out", str(out)),
    )
    args.baseline = None  # as `flightapp evaluate` without --baseline
    assert cli.run(args) == cli.EXIT_OK
    report = json.loads(out.read_text())
    p = report["p_controller"]
    assert p["source"] == f"--config {app} (as land flies it)"
    assert (p["kp_per_s"], p["max_speed_m_s"]) == (1.2, 0.4)
    assert p["control_period_s"] == pytest.approx(0.04)
    assert p["max_missed"] == 8  # safety.max_frame_age_s 0.3 s at 25 Hz
    assert report["results"]["paper / p-controller"]["summary"]["tests"] == 1
    # and the default config is the one `land` reads by default, with no tuned gains
    defaults = parser.parse_args(["evaluate"])
    assert (defaults.config, defaults.baseline) == (Path("configs/boat.yaml"), None)


def test_evaluate_refuses_an_app_config_whose_camera_is_not_the_evaluations(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from flightapp.policy import cli

    app = tmp_path / "app.yaml"
    app.write_text("camera: {width_px: 320, height_px: 240}\n")
    out = tmp_path / "eval.json"
    _, args = _evaluate_args(
        *("--config", str(app), "--controller", "p", "--scenario", "paper", "--out", str(out))
    )
    args.baseline = None
    assert cli.run(args) == cli.EXIT_USAGE
    assert f"--config {app}: camera 320x240 90 deg" in capsys.readouterr().err
    assert not out.exists(), "refused before any flight"


def test_the_p_rows_environment_keeps_the_attempts_time_limit() -> None:
    from flightapp.policy import cli
    from flightapp.policy.env_config import EnvConfig

    base = EnvConfig(control_period_s=0.1, max_steps=1000, max_speed_m_s=1.5)
    env = cli._p_env(base, {"control_period_s": 0.05, "max_speed_m_s": 0.25})
    assert (env.control_period_s, env.max_steps) == (0.05, 2000)  # 100 s either way
    assert env.max_speed_m_s == 1.5, "wide enough not to clip the P's own 0.25 m/s"


def test_a_bad_app_config_is_exit_2_and_only_the_p_row_needs_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from flightapp.policy import cli

    missing = tmp_path / "nowhere.yaml"
    out = tmp_path / "eval.json"
    _, args = _evaluate_args("--config", str(missing), "--scenario", "paper", "--out", str(out))
    args.baseline = None
    assert cli.run(args) == cli.EXIT_USAGE
    assert "--config: " in capsys.readouterr().err
    _, args = _evaluate_args(
        *("--config", str(missing), "--controller", "track", "--scenario", "paper"),
        *("--mode", "fast", "--tests", "1", "--attempts", "1", "--out", str(out)),
    )
    args.baseline = None
    assert cli.run(args) == cli.EXIT_OK, "track alone never reads the app config"
    assert "p_controller" not in json.loads(out.read_text())
