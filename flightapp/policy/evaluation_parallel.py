"""The evaluation's tests in worker processes (``flightapp evaluate --workers N``).

Every test depends only on the scenario's environment, its placement (``placements(cfg, tests,
seed)``) and seeds derived from the run's seed and its index (``run_test``), so the tests can
fly in any process and any order: the results are those of ``run_protocol`` in this process,
test by test, for every worker count. Workers are spawned (not forked: onnxruntime and OpenCV
keep threads a fork would copy half of); each builds its environment and its controller once,
from a picklable factory, then flies the tests it is handed.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from typing import Any

from flightapp.policy.env import EnvConfig, LandingEnv, Placement
from flightapp.policy.evaluation import NedController, placements, run_protocol, run_test
from flightapp.policy.interface import Controller
from flightapp.policy.progress import ProgressBar

ControllerFactory = Callable[[], Controller | NedController]
"""Builds a fresh controller; must pickle (a module-level function or class, or a
``functools.partial`` of one) to reach the workers."""

_worker: tuple[LandingEnv, Controller | NedController, list[Placement], int, int] | None = None
"""This worker process's environment, controller, placements, attempts and seed."""


def _init_worker(
    make_controller: ControllerFactory,
    env_factory: Callable[[EnvConfig], LandingEnv],
    cfg: EnvConfig,
    tests: int,
    attempts: int,
    seed: int,
) -> None:
    global _worker
    _worker = (env_factory(cfg), make_controller(), placements(cfg, tests, seed), attempts, seed)


def _fly_test(test: int) -> dict[str, Any]:
    assert _worker is not None, "not a worker process (no _init_worker)"
    env, controller, bases, attempts, seed = _worker
    return run_test(env, controller, bases[test], test, attempts, seed)


def check_workers(workers: int) -> int:
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers: {workers!r}, expected a whole number ≥ 1 (processes)")
    return workers


def run_protocol_parallel(
    make_controller: ControllerFactory,
    cfg: EnvConfig,
    tests: int = 100,
    attempts: int = 10,
    seed: int = 0,
    workers: int = 1,
    env_factory: Callable[[EnvConfig], LandingEnv] = LandingEnv,
    progress: bool = False,
    on_test: Callable[[list[dict[str, Any]]], None] | None = None,
    label: str = "",
) -> list[dict[str, Any]]:
    """``run_protocol`` with the tests spread over ``workers`` processes (1: this process).

    ``on_test`` gets the finished tests so far, in test order, after each one finishes; the
    progress bar counts finished tests. The result is in test order."""
    check_workers(workers)
    workers = min(workers, tests)
    if workers <= 1:
        return run_protocol(
            make_controller(), cfg, tests, attempts, seed, env_factory, progress, on_test
        )
    done: dict[int, dict[str, Any]] = {}
    pool = ProcessPoolExecutor(
        workers,
        mp_context=multiprocessing.get_context("spawn"),
        initializer=_init_worker,
        initargs=(make_controller, env_factory, cfg, tests, attempts, seed),
    )
    bar = ProgressBar(tests, label or f"{workers} workers", enabled=progress)
    try:
        pending: set[Future[dict[str, Any]]] = {pool.submit(_fly_test, i) for i in range(tests)}
        while pending:
            finished, pending = wait(pending, return_when=FIRST_COMPLETED)
            for f in finished:
                r = f.result()  # a worker's exception is raised here
                done[r["test"]] = r
                bar.update()
                if on_test is not None:
                    on_test([done[i] for i in sorted(done)])
    finally:
        bar.close()
        # After an error or Ctrl-C: drop the queued tests; the running ones end on their own.
        pool.shutdown(wait=True, cancel_futures=True)
    return [done[i] for i in range(tests)]
