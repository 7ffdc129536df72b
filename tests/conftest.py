"""Shared fixtures: stub subprocesses that are always ended, with their log shown on failure."""

from __future__ import annotations

import os
import random
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from stubproc import StubProcess, start_stub

FLAVOUR_SEED_ENV = "FLIGHTAPP_FLAVOUR_SEED"
"""The run's seed for the flight tests that fly one stub flavour per run (``run_flavour`` in
test_flights.py). Unset: drawn at random by the controlling process before any worker starts
(the workers inherit it, so all collect the same tests), and printed in the header."""


def pytest_configure(config: pytest.Config) -> None:
    """Draw the run's seed (kept in pytest's cache: ``--lf`` and ``--sw`` reuse the last one, so
    a failed flight's ``[flavour]`` id is collected again). Workers on other machines
    (``--tx ssh=...``) do not inherit it: set ``FLIGHTAPP_FLAVOUR_SEED`` for those."""
    if FLAVOUR_SEED_ENV in os.environ:
        return
    cache = getattr(config, "cache", None)
    reuse = getattr(config.option, "lf", False) or getattr(config.option, "stepwise", False)
    seed = cache.get("flightapp/flavour_seed", None) if cache is not None and reuse else None
    if seed is None:
        seed = random.SystemRandom().randrange(1_000_000)
    if cache is not None:
        cache.set("flightapp/flavour_seed", seed)
    os.environ[FLAVOUR_SEED_ENV] = str(seed)


def pytest_report_header(config: pytest.Config) -> str:
    seed = os.environ[FLAVOUR_SEED_ENV]
    return f"stub flavours per run: {FLAVOUR_SEED_ENV}={seed} (set it to fly the same again)"


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo[None]) -> Any:
    """Keep each phase's report on the item, so fixtures can tell whether the test failed."""
    report = yield
    setattr(item, f"rep_{report.when}", report)
    return report


StubFactory = Callable[..., StubProcess]


@pytest.fixture
def stub_factory(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[StubFactory]:
    """``stub_factory(*cli_args, warmup_s=, sets={key: yaml}, camera=False)`` starts a stub
    for this test (``camera=True``: with its rendered camera, see ``StubProcess.camera_url``).

    At teardown every stub is stopped by its handle (SIGTERM, then SIGKILL); a stub that was
    flown (``flight`` marker) and is still armed at the end fails the test, ArduPilot-autotest
    style; a failed test prints each stub's log.
    """
    stubs: list[StubProcess] = []

    def start(*args: str, **kwargs: Any) -> StubProcess:
        stub = start_stub(tmp_path / f"stub{len(stubs)}", *args, **kwargs)
        stubs.append(stub)
        return stub

    yield start
    problems = []
    is_flight = request.node.get_closest_marker("flight") is not None
    for stub in stubs:
        code = stub.stop()
        if code != 0:
            problems.append(f"stub sysid {stub.sysid} exited with {code}")
        elif stub.final_outcome is None:
            problems.append(f"stub sysid {stub.sysid} wrote no outcome")
        elif is_flight and stub.final_outcome.get("armed"):
            problems.append(f"stub sysid {stub.sysid}: the vehicle was left ARMED")
    call_report = getattr(request.node, "rep_call", None)
    if problems or (call_report is not None and call_report.failed):
        for stub in stubs:
            print(f"---- stub sysid {stub.sysid} port {stub.port} log ----")
            print(stub.log_text()[-20000:])
    if problems:
        pytest.fail("; ".join(problems))
