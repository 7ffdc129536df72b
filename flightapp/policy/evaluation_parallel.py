"""The evaluation's tests in worker processes (``flightapp evaluate --workers N``).

Every test depends only on the scenario's environment, its placement (``placements(cfg, tests,
seed)``) and seeds derived from the run's seed and its index (``run_test``), so the tests can
fly in any process and any order: the results are those of ``run_protocol`` in this process,
test by test, for every worker count. Workers are spawned (not forked: onnxruntime and OpenCV
keep threads a fork would copy half of) once per ``EvaluationPool``; each builds a run's
environment and controller from its picklable ``Job`` at the first test of that run it is
handed, then reuses them for the run's other tests.
"""

from __future__ import annotations

import itertools
import multiprocessing
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from types import TracebackType
from typing import Any

from flightapp.policy.env import EnvConfig, LandingEnv, Placement
from flightapp.policy.evaluation import NedController, placements, run_protocol, run_test
from flightapp.policy.interface import Controller
from flightapp.policy.progress import ProgressBar

ControllerFactory = Callable[[], Controller | NedController]
"""Builds a fresh controller; must pickle (a module-level function or class, or a
``functools.partial`` of one) to reach the workers."""


@dataclass(frozen=True)
class Job:
    """One protocol run, as a worker needs it (pickled with every test it is sent)."""

    key: int
    make_controller: ControllerFactory
    env_factory: Callable[[EnvConfig], LandingEnv]
    cfg: EnvConfig
    tests: int
    attempts: int
    seed: int


_current: tuple[int, LandingEnv, Controller | NedController, list[Placement]] | None = None
"""This worker process's run: its job key, environment, controller and placements."""


def _fly_test(job: Job, test: int) -> dict[str, Any]:
    global _current
    if _current is None or _current[0] != job.key:
        env = job.env_factory(job.cfg)
        _current = (job.key, env, job.make_controller(), placements(job.cfg, job.tests, job.seed))
    _, env, controller, bases = _current
    return run_test(env, controller, bases[test], test, job.attempts, job.seed)


def check_workers(workers: int) -> int:
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers: {workers!r}, expected a whole number ≥ 1 (processes)")
    return workers


class EvaluationPool:
    """``workers`` spawned processes for several protocol runs in a row (1: none, every run in
    this process). A context manager: leaving it, after an error or Ctrl-C too, drops the
    queued tests and waits for the running ones."""

    def __init__(self, workers: int = 1) -> None:
        self.workers = check_workers(workers)
        self._pool: ProcessPoolExecutor | None = None
        self._keys = itertools.count()

    def __enter__(self) -> EvaluationPool:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def run(
        self,
        make_controller: ControllerFactory,
        cfg: EnvConfig,
        tests: int = 100,
        attempts: int = 10,
        seed: int = 0,
        env_factory: Callable[[EnvConfig], LandingEnv] = LandingEnv,
        progress: bool = False,
        on_test: Callable[[list[dict[str, Any]]], None] | None = None,
        label: str = "",
    ) -> list[dict[str, Any]]:
        """``run_protocol`` over the workers. ``on_test`` gets the finished tests so far, in test
        order, after each one finishes; the progress bar counts finished tests. The result is
        in test order."""
        if self.workers == 1 or tests <= 1:
            return run_protocol(
                make_controller(), cfg, tests, attempts, seed, env_factory, progress, on_test
            )
        if self._pool is None:
            self._pool = ProcessPoolExecutor(
                self.workers, mp_context=multiprocessing.get_context("spawn")
            )
        job = Job(next(self._keys), make_controller, env_factory, cfg, tests, attempts, seed)
        done: dict[int, dict[str, Any]] = {}
        with ProgressBar(tests, label or f"{self.workers} workers", enabled=progress) as bar:
            pending: set[Future[dict[str, Any]]] = {
                self._pool.submit(_fly_test, job, i) for i in range(tests)
            }
            try:
                while pending:
                    finished, pending = wait(pending, return_when=FIRST_COMPLETED)
                    for f in finished:
                        r = f.result()  # a worker's exception is raised here
                        done[r["test"]] = r
                        bar.update()
                        if on_test is not None:
                            on_test([done[i] for i in sorted(done)])
            finally:
                for f in pending:
                    f.cancel()
        return [done[i] for i in range(tests)]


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
    """One protocol run over ``workers`` processes (1: this process); ``EvaluationPool.run``."""
    with EvaluationPool(workers) as pool:
        return pool.run(
            make_controller, cfg, tests, attempts, seed, env_factory, progress, on_test, label
        )
