"""``flightapp train / export / evaluate`` (the policy's sub-commands) and the shipped model."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest

from flightapp.policy import cli
from flightapp.policy.actor import OnnxActor
from flightapp.policy.env import EnvConfig
from flightapp.policy.evaluation import actor_env_config

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "models" / "actor.onnx"


def parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="flightapp")
    cli.add_parsers(parser.add_subparsers(dest="command", required=True))
    return parser.parse_args(argv)


def test_the_three_sub_commands_parse_with_their_defaults() -> None:
    assert parse(["train"]).config == Path("configs/train.yaml")
    assert parse(["export", "ck.zip"]).out == Path("models/actor.onnx")
    ev = parse(["evaluate"])
    assert (ev.mode, ev.tests, ev.attempts, ev.model) == ("pixels", 100, 10, cli.DEFAULT_MODEL)
    assert ev.workers == 1


def test_a_bad_training_key_is_a_usage_error_naming_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    args = parse(["train", "--config", str(ROOT / "configs/train.yaml"), "--set", "env.speed=3"])
    assert cli.run(args) == cli.EXIT_USAGE
    assert "speed" in capsys.readouterr().err


def test_the_shipped_model_loads_and_matches_the_flight_defaults() -> None:
    actor = OnnxActor.load(SHIPPED, image_size=(640, 480), hfov_deg=90.0)
    meta = json.loads(SHIPPED.with_suffix(".json").read_text())
    assert meta["evaluation"], "the shipped model carries its evaluation figures"
    env = actor_env_config(actor)
    assert isinstance(env, EnvConfig) and env.layout == actor.meta.layout.version


def test_evaluate_runs_the_protocol_for_both_controllers(tmp_path: Path) -> None:
    out = tmp_path / "eval.json"
    args = parse(
        [
            *("evaluate", "--mode", "fast", "--tests", "3", "--attempts", "2"),
            *("--scenario", "paper", "--model", str(SHIPPED), "--out", str(out)),
            *("--baseline", str(ROOT / "configs/baseline.yaml")),
        ]
    )
    assert cli.run(args) == cli.EXIT_OK
    report = json.loads(out.read_text())
    assert set(report["results"]) == {"paper / actor", "paper / p-controller"}
    for r in report["results"].values():
        assert r["summary"]["tests"] == 3 and len(r["tests"]) == 3


@pytest.mark.parametrize("bad", ["0", "-2", "two"])
def test_evaluate_refuses_a_worker_count_below_one(
    bad: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as e:
        parse(["evaluate", "--workers", bad])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "--workers" in err and "at least 1" in err


@pytest.mark.timeout(120)
def test_evaluate_with_two_workers_flies_the_new_scenarios(tmp_path: Path) -> None:
    """Two worker processes; the tracking controller descends at the scenario's 1 m/s."""
    out = tmp_path / "eval.json"
    args = parse(
        [
            *("evaluate", "--mode", "fast", "--tests", "2", "--attempts", "1", "--workers", "2"),
            *("--scenario", "descent 1 m/s", "--scenario", "turning boat"),
            *("--controller", "track", "--model", str(SHIPPED), "--out", str(out)),
        ]
    )
    assert cli.run(args) == cli.EXIT_OK
    report = json.loads(out.read_text())
    assert set(report["results"]) == {"descent 1 m/s / track", "turning boat / track"}
    assert report["workers"] == 2
    assert report["results"]["descent 1 m/s / track"]["track_gains"]["descent_m_s"] == 1.0
    assert report["results"]["turning boat / track"]["track_gains"]["descent_m_s"] == 0.3
    for r in report["results"].values():
        assert [t["test"] for t in r["tests"]] == [0, 1]
