"""``flightapp train``, ``flightapp export`` and ``flightapp evaluate``.

``flightapp/cli.py`` wires these in with ``add_parsers(subparsers)`` and ``run(args)``; the module
also runs on its own (``python -m flightapp.policy.cli train ...``). torch is imported only by
``train`` and ``export``; ``evaluate`` runs the ONNX actor on onnxruntime.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import os
import platform
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import yaml

EXIT_OK = 0
EXIT_USAGE = 2
DEFAULT_MODEL = Path("models/actor.onnx")
DEFAULT_BASELINE = Path("configs/baseline.yaml")
"""The P gains ``--tune-baseline`` found (kp 2.5/s at the actor's ±1.5 m/s): ``--baseline``."""
DEFAULT_APP_CONFIG = Path("configs/boat.yaml")
CONTROLLER_SETS = {
    "both": ("actor", "p-controller"),
    "actor": ("actor",),
    "p": ("p-controller",),
    "track": ("track",),
    "p+track": ("p-controller", "track"),
    "all": ("actor", "p-controller", "track"),
}


def _overrides(pairs: Sequence[str], option: str = "--set") -> dict[str, Any]:
    """``KEY=VALUE`` pairs (values parsed as YAML) of ``train --set``, ``evaluate --set`` and
    ``--track-set``; a malformed pair is a ValueError naming it."""
    out = {}
    for kv in pairs:
        if "=" not in kv:
            raise ValueError(f"{option} {kv!r}: expected KEY=VALUE")
        key, value = kv.split("=", 1)
        try:
            out[key] = yaml.safe_load(value)
        except yaml.YAMLError:
            raise ValueError(f"{option} {key}: {value!r} is not a YAML value") from None
    return out


def _workers(text: str) -> int:
    """``--workers``: a whole number ≥ 1."""
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1:
        raise argparse.ArgumentTypeError(
            f"{text!r}: expected a whole number of worker processes, at least 1"
        )
    return n


def add_parsers(subparsers: Any) -> None:
    """Add ``train``, ``export`` and ``evaluate`` to an argparse sub-parser set."""
    tr = subparsers.add_parser("train", help="train the landing actor (needs the train extra)")
    tr.add_argument("--config", type=Path, default=Path("configs/train.yaml"))
    tr.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    tr.add_argument("--ship", action="store_true", help="copy the result to models/actor.*")

    ex = subparsers.add_parser("export", help="export an SB3 checkpoint to ONNX + metadata")
    ex.add_argument("checkpoint", type=Path)
    ex.add_argument("--config", type=Path, default=Path("configs/train.yaml"))
    ex.add_argument("--out", type=Path, default=DEFAULT_MODEL)
    ex.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="the overrides the run was trained with (as for train: they go into the metadata)",
    )

    ev = subparsers.add_parser(
        "evaluate", help="the paper's protocol: actor vs P-controller (vs the tracking controller)"
    )
    ev.add_argument("--model", type=Path, default=DEFAULT_MODEL)
    ev.add_argument(
        "--config",
        type=Path,
        default=DEFAULT_APP_CONFIG,
        help="the app config `land` flies: the p-controller row is its P-controller (gain, "
        "limit, control rate, frame-age bridging; default configs/boat.yaml)",
    )
    ev.add_argument(
        "--baseline",
        type=Path,
        help="fly the p-controller row with these gains at the actor's scale and period "
        f"instead (the tables before 2026-12-24: {DEFAULT_BASELINE})",
    )
    ev.add_argument("--mode", choices=("pixels", "fast"), default="pixels")
    ev.add_argument("--tests", type=int, default=100)
    ev.add_argument("--attempts", type=int, default=10)
    ev.add_argument("--seed", type=int, default=2026)
    ev.add_argument(
        "--scenario",
        action="append",
        default=[],
        help="paper, 'boat 0.5 m/s', 'boat 1 m/s', 'boat 2 m/s', 'boat 4 m/s', 'turning boat', "
        "'descent 1 m/s', 'boat changing speed' (default: all; flightapp/policy/evaluation.py "
        "SCENARIOS)",
    )
    ev.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a condition of every selected scenario (a Scenario field of "
        "flightapp/policy/evaluation.py): boat_speed_m_s, boat_speed_max_m_s (the boat changes "
        "speed up to it), boat_accel_m_s2, boat_speed_change_s, boat_heading_deg (fixed course; "
        "null: random), boat_turn_radius_m, sea_state, wind_speed_m_s, gust_sigma_m_s, "
        "descent_m_s, extra_latency_s (command latency on top of the detector's); recorded in "
        "the output",
    )
    ev.add_argument(
        "--workers",
        type=_workers,
        default=1,
        help="worker processes flying the tests (default 1; the results are the same for any "
        "count, test by test)",
    )
    ev.add_argument(
        "--controller",
        choices=tuple(CONTROLLER_SETS),
        default="both",
        help="both = actor and p; track = the target filter + tracking controller",
    )
    ev.add_argument(
        "--track-set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a TrackGains field of the tracking controller (kp_per_s=1.5, ...)",
    )
    ev.add_argument("--out", type=Path, default=Path("out/evaluation.json"))
    ev.add_argument("--markdown", type=Path, help="also write the tables as Markdown here")
    ev.add_argument(
        "--tune-baseline",
        action="store_true",
        help="grid-search the P-controller's gains (fast mode) instead, print the table",
    )


def run(args: argparse.Namespace) -> int:
    try:
        if args.command == "train":
            return _train(args)
        if args.command == "export":
            return _export(args)
        if args.command == "evaluate":
            return _evaluate(args)
    except (ValueError, OSError) as e:
        print(f"flightapp {args.command}: {e}", file=sys.stderr)
        return EXIT_USAGE
    raise AssertionError(f"unhandled command {args.command!r}")


def _train(args: argparse.Namespace) -> int:
    import shutil

    from flightapp.policy.train import train
    from flightapp.policy.train_config import load_train_config

    cfg = load_train_config(args.config, _overrides(args.set))
    train(cfg)
    if args.ship:
        out = Path(cfg.out_dir)
        DEFAULT_MODEL.parent.mkdir(parents=True, exist_ok=True)
        for name in ("actor.onnx", "actor.json"):
            shutil.copy(out / name, DEFAULT_MODEL.parent / name)
        print(f"shipped {DEFAULT_MODEL}")
    return EXIT_OK


def _export(args: argparse.Namespace) -> int:
    from flightapp.policy.export import export_checkpoint
    from flightapp.policy.train_config import load_train_config

    cfg = load_train_config(args.config, _overrides(args.set))
    path = export_checkpoint(args.checkpoint, cfg, args.out)
    print(f"wrote {path} and {path.with_suffix('.json')}")
    return EXIT_OK


def load_gains(path: Path) -> Any:
    from flightapp.policy.baseline import PGains

    data = yaml.safe_load(path.read_text()) or {}
    return PGains(**data.get("gains", {}))


def _evaluate(args: argparse.Namespace) -> int:
    from flightapp.policy.actor import OnnxActor
    from flightapp.policy.evaluation import (
        SCENARIOS,
        actor_env_config,
        override_scenario,
        scenario_env,
    )
    from flightapp.policy.evaluation_parallel import EvaluationPool

    actor = OnnxActor.load(args.model)
    base = actor_env_config(actor)
    if actor.residual:  # a v3 model flies on the tracker: the env is v1, its P-scale as always
        from flightapp.policy.residual_eval import evaluation_env

        base = evaluation_env(base)
    if args.tune_baseline:
        return _tune(base, args)
    wanted = CONTROLLER_SETS[args.controller]
    p_spec = _p_spec(args, base) if "p-controller" in wanted else {}
    track_overrides = _overrides(args.track_set, "--track-set")
    scenario_overrides = _overrides(args.set)
    scenarios = args.scenario or list(SCENARIOS)
    for name in scenarios:
        if name not in SCENARIOS:
            raise ValueError(f"--scenario {name!r}: known scenarios are {sorted(SCENARIOS)}")
        override_scenario(SCENARIOS[name], scenario_overrides)  # refused before any flight
    report: dict[str, Any] = {
        "date_utc": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "machine": f"{platform.machine()}, {os.cpu_count()} cpus, "
        f"python {platform.python_version()}",
        "mode": args.mode,
        "tests": args.tests,
        "attempts": args.attempts,
        "seed": args.seed,
        "workers": args.workers,
        "model": str(args.model),
        "model_sha256": actor.meta.sha256,
        "overrides": scenario_overrides,
        "results": {},
    }
    if p_spec:
        report["baseline_gains"] = vars(p_spec["gains"])
        report["p_controller"] = {k: v for k, v in p_spec.items() if k not in ("gains", "factory")}
    if "track" in wanted:
        report["track_gains"] = dataclasses.asdict(_track_gains(base, track_overrides))

    with EvaluationPool(args.workers) as pool:
        for name in scenarios:
            cfg = scenario_env(base, name, args.mode, overrides=scenario_overrides)
            conditions = dataclasses.asdict(override_scenario(SCENARIOS[name], scenario_overrides))
            flown = _factories(args, wanted, cfg, p_spec, track_overrides)
            for label, (make, label_cfg) in flown.items():
                extra: dict[str, Any] = {"scenario": conditions}
                if label == "track":  # the scenario's own descent rate is in its gains
                    extra["track_gains"] = dataclasses.asdict(_track_gains(cfg, track_overrides))
                _run_one(pool, args, report, f"{name} / {label}", make, label_cfg, extra)
    print(f"wrote {args.out}")
    if args.markdown:
        from flightapp.policy.evaluation_report import report_markdown

        args.markdown.parent.mkdir(parents=True, exist_ok=True)
        args.markdown.write_text(report_markdown(report))
        print(f"wrote {args.markdown}")
    return EXIT_OK


def _p_spec(args: argparse.Namespace, base: Any) -> dict[str, Any]:
    """The P-controller the p-controller row flies, as ``land`` flies it from ``--config``
    (``controllers.make_p_controller``: its gain and limit at the mission's control rate), or
    with ``--baseline``'s gains at the actor's scale and period (the earlier tables)."""
    from functools import partial

    if args.baseline is not None:
        from flightapp.policy.evaluation import make_baseline

        gains = load_gains(args.baseline)
        return {
            "source": f"--baseline {args.baseline}",
            "gains": gains,
            "kp_per_s": gains.kp_per_s,
            "max_speed_m_s": base.max_speed_m_s,
            "control_period_s": base.control_period_s,
            "factory": lambda cfg: partial(make_baseline, cfg, gains),
        }
    from flightapp.config import load_config
    from flightapp.controllers import make_p_controller
    from flightapp.errors import ConfigError

    try:
        app = load_config(args.config)
    except ConfigError as e:  # the evaluation's own usage error: exit 2, naming it
        raise ValueError(f"--config: {e}") from e
    cam = app.camera
    if (cam.width_px, cam.height_px, cam.hfov_deg) != (
        base.image_w_px,
        base.image_h_px,
        base.hfov_deg,
    ):
        raise ValueError(
            f"--config {args.config}: camera {cam.width_px}x{cam.height_px} {cam.hfov_deg:g} deg, "
            f"the evaluation's is {base.image_w_px}x{base.image_h_px} {base.hfov_deg:g} deg"
        )
    p = make_p_controller(app)
    return {
        "source": f"--config {args.config} (as land flies it)",
        "gains": p.gains,
        "kp_per_s": p.gains.kp_per_s,
        "max_speed_m_s": p.scaling.max_speed_m_s,
        "control_period_s": p.period_s,
        "max_missed": p.builder.max_missed,
        "factory": lambda cfg: partial(make_p_controller, app),
    }


def _p_env(cfg: Any, spec: dict[str, Any]) -> Any:
    """The scenario's environment at the P-controller's control period, its action scale wide
    enough not to clip the P's own limit, and as many steps as keep the attempt's time limit.
    (The controller is the one ``land`` flies; the supervisor's pauses around it are not in the
    environment, for any controller.)"""
    period = spec["control_period_s"]
    return dataclasses.replace(
        cfg,
        control_period_s=period,
        max_speed_m_s=max(cfg.max_speed_m_s, spec["max_speed_m_s"]),
        max_steps=max(1, round(cfg.max_steps * cfg.control_period_s / period)),
    )


def _factories(
    args: argparse.Namespace,
    wanted: Sequence[str],
    cfg: Any,
    p_spec: dict[str, Any],
    track: dict[str, Any],
) -> dict[str, tuple[Any, Any]]:
    """The controllers to fly, each as (factory, environment): factories, not controllers, as
    each worker process builds its own (a factory must pickle)."""
    from functools import partial

    from flightapp.policy.actor import OnnxActor
    from flightapp.policy.evaluation import TrackAgent

    out: dict[str, tuple[Any, Any]] = {}
    if "actor" in wanted:
        if OnnxActor.load(args.model).residual:
            from flightapp.policy.residual_eval import load_residual_agent

            out["actor"] = (partial(load_residual_agent, cfg, args.model), cfg)
        else:
            out["actor"] = (partial(OnnxActor.load, args.model), cfg)
    if "p-controller" in wanted:
        out["p-controller"] = (p_spec["factory"](cfg), _p_env(cfg, p_spec))
    if "track" in wanted:
        out["track"] = (partial(TrackAgent, cfg, _track_gains(cfg, track)), cfg)
    return out


def _run_one(
    pool: Any,
    args: argparse.Namespace,
    report: dict[str, Any],
    key: str,
    make: Any,
    cfg: Any,
    extra: dict[str, Any],
) -> None:
    """Fly one scenario / controller; ``report["results"][key]`` and ``--out`` are updated after
    every finished test, so a long run that is stopped still has its data."""
    from flightapp.policy.evaluation_report import summarise, table_i_markdown

    def record(done: list[dict[str, Any]]) -> None:
        report["results"][key] = {"summary": summarise(done), "tests": done, **extra}
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(report, indent=1))

    print(f"== {key} ({args.mode}, {args.tests} tests, {args.workers} workers)", flush=True)
    results = pool.run(
        make, cfg, args.tests, args.attempts, args.seed, progress=True, on_test=record, label=key
    )
    record(results)
    summary = report["results"][key]["summary"]
    print(json.dumps({k: v for k, v in summary.items() if k != "table_i"}))
    print(table_i_markdown(summary), flush=True)


def _track_gains(cfg: Any, overrides: dict[str, Any]) -> Any:
    """The tracking controller's gains for an environment: its descent rate and blind height,
    then the ``--track-set`` overrides (a bad key is a usage error naming it)."""
    from flightapp.policy.track import TrackGains

    known = {f.name for f in dataclasses.fields(TrackGains)}
    for key in overrides:
        if key not in known:
            raise ValueError(f"--track-set {key}: not a TrackGains field ({sorted(known)})")
    defaults = {"descent_m_s": cfg.descent_m_s, "commit_below_m": cfg.blind_below_m}
    return TrackGains(**(defaults | overrides))


def _tune(base: Any, args: argparse.Namespace) -> int:
    from flightapp.policy.evaluation import scenario_env, tune_baseline

    kps, kds = (0.5, 0.8, 1.2, 1.8, 2.5, 3.5, 5.0), (0.0, 0.1)
    rows: list[dict[str, Any]] = []
    for name in args.scenario or ["paper", "boat 1 m/s", "boat 2 m/s"]:
        cfg = scenario_env(base, name, "fast", overrides=_overrides(args.set))
        for r in tune_baseline(cfg, kps, kds, args.tests, args.seed):
            rows.append({"scenario": name, **r})
    print("| scenario | kp (1/s) | kd | success % (3 attempts) | first attempt % |")
    print("|---|---:|---:|---:|---:|")
    for r in rows:
        print(
            f"| {r['scenario']} | {r['kp']} | {r['kd']} | {r['success_pct']:.0f} "
            f"| {r['first_attempt_pct']:.0f} |"
        )
    return EXIT_OK


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="flightapp", description=__doc__.splitlines()[0])
    add_parsers(parser.add_subparsers(dest="command", required=True))
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())
