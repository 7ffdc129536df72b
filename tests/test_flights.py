"""The product flown end to end: ``flightapp land`` (and ``check``) as a subprocess over UDP
against the stub process with its rendered camera, in real time.

Judged on the stub's ground-truth outcome record (where the vehicle came to rest, whether it is
armed, which modes it went through, which setpoints it received), then on the app's exit code
and its flight log (``ticks.jsonl``, ``events.jsonl``, ``summary.json`` in ``log.dir``).

Each flight is kept short: take-off to 6 m, the boat 3.6 m from home, a 0.5 m/s descent, and
the stub's RTL at a low return altitude (``RTL_RETURN_ALT`` 4 m: PX4 then returns at the height
it is at, and descends from ``RTL_DESCEND_ALT`` 2 m). Faults are injected while the app is seen
descending in its own flight log (``POST /fault`` to the stub's camera server), not at a fixed
sim time, so a slow machine shifts the flight, not the fault's place in it. Nothing here asserts
on wall-clock timing; the timeouts only bound a hung flight.

Every app is ended by its handle (SIGINT, wait, SIGKILL) and its log is printed on failure; the
``stub_factory`` fixture ends every stub and fails a flight that leaves the vehicle armed.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
import zlib
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from conftest import StubFactory
from stubproc import StubProcess, free_udp_port

from sitl_stub.fuzz import malformed_mavlink

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "boat.yaml"

pytestmark = pytest.mark.flight

SAFE_PARAMS = {"params.COM_OBL_RC_ACT": "5"}
"""The vehicle as ``flightapp check --fix`` leaves it: PX4's default offboard-loss action 0 is a
blind descent without RC, which the preflight refuses (docs/FACTS.md §7)."""
STUB_SETS = {
    "boat.north_m": "3",
    "boat.east_m": "2",
    "params.RTL_RETURN_ALT": "4",
    "params.RTL_DESCEND_ALT": "2",
    **SAFE_PARAMS,
}
"""The boat close to home; RTL at the height it is at (short returns)."""
APP_SETS = {
    "mission.takeoff_alt_m": "6",
    "safety.search_altitude_m": "6",
    "mission.descent_rate_m_s": "0.5",
    "log.plots": "false",
}
APP_SYSID = 1
"""The app's own MAVLink system id (``vehicle.system_id``'s default); the stubs' ids differ."""
ARDUPILOT_SAFE_PARAMS = {"params.FS_GCS_ENABLE": "1", "params.MAV_GCS_SYSID": str(APP_SYSID)}
"""ArduCopter as ``flightapp check --fix`` leaves it: its GCS failsafe on (default 0: the app
dies, the copter hovers in GUIDED for ever) and watching the app's id (default 255, which the
app is not), docs/FACTS.md §7."""
ARDUPILOT_STUB_SETS = {
    "boat.north_m": "3",
    "boat.east_m": "2",
    "params.RTL_ALT": "400",
    "params.RTL_LOIT_TIME": "1000",
    **ARDUPILOT_SAFE_PARAMS,
}
"""``STUB_SETS`` for the ArduPilot flavour (ArduCopter's names and units: RTL_ALT in cm)."""
ARDUPILOT_APP_SETS = {"vehicle.autopilot": "ardupilot"}
FLAVOURS = {
    "px4": (STUB_SETS, {}),
    "ardupilot": (ARDUPILOT_STUB_SETS, ARDUPILOT_APP_SETS),
}
"""Per stub flavour (``--autopilot``): the stub's sets and the app's sets."""
RETURN_MODE = {"px4": "AUTO_RTL", "ardupilot": "RTL"}
LAND_MODE = {"px4": "AUTO_LAND", "ardupilot": "LAND"}
"""The stub's names (outcome record, ``mode`` events) of each flavour's return and land."""


def run_flavour(name: str) -> list[str]:
    """The one flavour a slow flight flies in this run, drawn from the run's seed
    (``FLIGHTAPP_FLAVOUR_SEED``, conftest.py) and the flight's name: over runs each of these
    flights meets both autopilots at the price of one flight. As a ``parametrize`` list, so
    the test's id names the flavour. ``FLIGHTAPP_FLAVOURS`` = ``px4``, ``ardupilot`` or
    ``both`` flies these flights against that flavour, or both, instead."""
    chosen = os.environ.get("FLIGHTAPP_FLAVOURS", "")
    if chosen:
        flavours = list(FLAVOURS) if chosen == "both" else [chosen]
        unknown = set(flavours) - set(FLAVOURS)
        if unknown:
            raise ValueError(f"FLIGHTAPP_FLAVOURS={chosen!r}: px4, ardupilot or both")
        return flavours
    seed = os.environ.get("FLIGHTAPP_FLAVOUR_SEED", "0")
    return [("px4", "ardupilot")[zlib.crc32(f"{seed}:{name}".encode()) % 2]]


SAFE_RESTS = {"touchdown_deck", "touchdown_hull", "touchdown_pad"}
"""Where a flight may end safely: anywhere solid. ``ditched`` and ``airborne`` are failures."""
APP_STOP_S = 20.0
"""SIGINT → exit: the shielded safe state may take ``handover.SAFE_STATE_TIMEOUT_S`` (10 s)."""


# -- the app as a subprocess ----------------------------------------------------------------------
class FlightApp:
    """One ``flightapp`` process and its flight log."""

    def __init__(self, proc: subprocess.Popen[bytes], workdir: Path, name: str) -> None:
        self.proc, self.workdir, self.name = proc, workdir, name
        self.log_root = workdir / "flights"
        self._tick_offset = 0
        self._tick_buf = b""

    @property
    def output_path(self) -> Path:
        return self.workdir / "output.txt"

    def output(self) -> str:
        return self.output_path.read_text(errors="replace") if self.output_path.exists() else ""

    @property
    def flight_dir(self) -> Path | None:
        dirs = sorted(p for p in self.log_root.glob("*") if p.is_dir())
        return dirs[0] if dirs else None

    def new_ticks(self) -> list[dict[str, Any]]:
        """Ticks written since the last call (complete lines only: the app flushes each)."""
        d = self.flight_dir
        if d is None or not (d / "ticks.jsonl").exists():
            return []
        with (d / "ticks.jsonl").open("rb") as f:
            f.seek(self._tick_offset)
            data = f.read()
        self._tick_offset += len(data)
        *lines, self._tick_buf = (self._tick_buf + data).split(b"\n")
        return [json.loads(line) for line in lines if line.strip()]

    def ticks(self) -> list[dict[str, Any]]:
        return _jsonl(self._require_dir() / "ticks.jsonl")

    def events(self) -> list[dict[str, Any]]:
        return _jsonl(self._require_dir() / "events.jsonl")

    def summary(self) -> dict[str, Any]:
        return dict(json.loads((self._require_dir() / "summary.json").read_text()))

    def _require_dir(self) -> Path:
        d = self.flight_dir
        assert d is not None, f"{self.name}: no flight log in {self.log_root}\n{self.output()}"
        return d

    def wait_exit(self, timeout_s: float) -> int:
        try:
            return self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            pytest.fail(f"{self.name} did not exit within {timeout_s:g} s\n{self.output()[-5000:]}")

    def wait_tick(
        self, what: str, pred: Callable[[dict[str, Any]], bool], timeout_s: float
    ) -> dict[str, Any]:
        """The first new tick that satisfies ``pred``."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for tick in self.new_ticks():
                if pred(tick):
                    return tick
            if self.proc.poll() is not None:
                pytest.fail(
                    f"{self.name} exited ({self.proc.returncode}) before {what}\n"
                    f"{self.output()[-5000:]}"
                )
            time.sleep(0.05)
        pytest.fail(f"{self.name}: no tick with {what} within {timeout_s:g} s")

    def stop(self) -> None:
        """End it by its handle: SIGINT (the app's own safe state), wait, then SIGKILL."""
        if self.proc.poll() is not None:
            return
        self.proc.send_signal(signal.SIGINT)
        try:
            self.proc.wait(timeout=APP_STOP_S)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(timeout=5.0)


def _jsonl(path: Path) -> list[dict[str, Any]]:
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


@contextlib.contextmanager
def flightapp(
    tmp_path: Path,
    command: str,
    url: str,
    camera_url: str | None,
    sets: dict[str, str] | None = None,
    name: str = "app",
    extra: list[str] | None = None,
) -> Iterator[FlightApp]:
    """Start ``python -m flightapp COMMAND`` with the test config; always end it."""
    workdir = tmp_path / name
    workdir.mkdir(parents=True, exist_ok=True)
    overrides = {
        **APP_SETS,
        "vehicle.url": url,
        "log.dir": str(workdir / "flights"),
        **({"camera.source": camera_url} if camera_url else {}),
        **(sets or {}),
    }
    cmd = [sys.executable, "-m", "flightapp", command, "--config", str(CONFIG), *(extra or [])]
    for key, value in overrides.items():
        cmd += ["--set", f"{key}={value}"]
    with (workdir / "output.txt").open("wb") as out:
        proc = subprocess.Popen(
            cmd, stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, cwd=ROOT
        )
    app = FlightApp(proc, workdir, f"flightapp {command}")
    try:
        yield app
    finally:
        app.stop()
        print(f"---- {app.name} (exit {proc.returncode}) output ----")
        print(app.output()[-20000:])


def fly(
    tmp_path: Path, stub: StubProcess, sets: dict[str, str] | None = None, name: str = "app"
) -> contextlib.AbstractContextManager[FlightApp]:
    """``flightapp land`` against ``stub`` (its MAVLink port and camera)."""
    return flightapp(
        tmp_path, "land", f"udpin://127.0.0.1:{stub.port}", stub.camera_url, sets, name
    )


# -- ground truth helpers ------------------------------------------------------------------------
def wait_stub(
    stub: StubProcess, what: str, pred: Callable[[dict[str, Any]], bool], timeout_s: float
) -> dict[str, Any]:
    deadline = time.monotonic() + timeout_s
    while True:
        snap = stub.snapshot()
        if pred(snap):
            return snap
        if time.monotonic() > deadline:
            pytest.fail(
                f"stub: not {what} within {timeout_s:g} s: outcome {snap['outcome']}, "
                f"armed {snap['armed']}, mode {snap['autopilot']['mode']}"
            )
        time.sleep(0.5)


def disarmed(snap: dict[str, Any]) -> bool:
    return not snap["armed"]


def assert_safe_end(snap: dict[str, Any]) -> None:
    assert snap["outcome"] in SAFE_RESTS, (snap["outcome"], snap["final_touchdown"])
    assert not snap["armed"]


def assert_log_survived_a_sigkill(app: FlightApp) -> list[dict[str, Any]]:
    """After a SIGKILL the flight log parses, but for at most its last line (a torn write): each
    line is flushed as it is written (``flightapp/flightlog.py``). Returns the ticks."""
    directory = app.flight_dir
    assert directory is not None, "the app made no flight log"
    parsed: dict[str, list[dict[str, Any]]] = {}
    for name in ("ticks.jsonl", "events.jsonl"):
        pieces = (directory / name).read_bytes().split(b"\n")
        pieces.pop()  # after the last newline: empty, or the one line a kill may tear
        parsed[name] = [json.loads(raw) for raw in pieces if raw.strip()]
    assert not (directory / "summary.json").exists(), "a killed app writes no summary"
    return parsed["ticks.jsonl"]


def descending_below(height_m: float) -> Callable[[dict[str, Any]], bool]:
    """A tick of the app tracking the boat and descending, below ``height_m``."""

    def pred(t: dict[str, Any]) -> bool:
        sp, h = t.get("setpoint"), t.get("height_m")
        return bool(t["phase"] == "track" and sp and sp[2] > 0.2 and h is not None and h < height_m)

    return pred


def mode_events(snap: dict[str, Any]) -> list[dict[str, Any]]:
    return [e for e in snap["events"] if e["kind"] in ("mode", "failsafe")]


def radius(ned: list[float]) -> float:
    return math.hypot(ned[0], ned[1])


@pytest.fixture(params=["px4", "ardupilot"])
def flavour(request: pytest.FixtureRequest) -> str:
    """The stub's autopilot flavour a test flies against (``sitl_stub --autopilot``). The
    ArduPilot-only flights (arming after a landing, the GCS failsafe) are at the end."""
    return str(request.param)


# -- the flights --------------------------------------------------------------------------------
@pytest.mark.timeout(150)
def test_static_boat_lands_on_the_deck(
    tmp_path: Path, stub_factory: StubFactory, flavour: str
) -> None:
    stub_sets, app_sets = FLAVOURS[flavour]
    stub = stub_factory(camera=True, sets=stub_sets, autopilot=flavour)
    with fly(tmp_path, stub, app_sets) as app:
        code = app.wait_exit(120)
    snap = stub.snapshot()
    assert snap["autopilot"]["kind"] == flavour
    assert code == 0, app.output()[-3000:]
    assert snap["outcome"] == "touchdown_deck", snap["final_touchdown"]
    assert snap["final_touchdown"]["error_m"] < 0.5
    assert len(snap["touchdowns"]) == 1, "one touchdown: no bounce, no landing elsewhere first"
    assert not snap["armed"]
    summary = app.summary()
    assert summary["outcome"] == "landed"
    assert summary["telemetry_conflicts"] == 0, "one vehicle: nothing it could not send"
    phases = summary["phases"]
    assert phases.index("acquire") < phases.index("track") < phases.index("disarmed")
    ticks = app.ticks()
    assert len(ticks) > 100
    assert {"t", "phase", "det", "det_age_s", "action", "setpoint"} <= set(ticks[-1])
    assert any(t["det"] is not None for t in ticks), "the detector saw the boat"


@pytest.mark.timeout(180)
@pytest.mark.parametrize("flavour", run_flavour("moving boat"))
def test_moving_boat_lands_on_the_deck(
    tmp_path: Path, stub_factory: StubFactory, flavour: str
) -> None:
    """A boat under way at 0.5 m/s (straight), flown with ``controller.kind: track`` (the
    deck's velocity fed forward) and otherwise the default config (30 m fence, 2 m/s cap). The
    default P-controller (0.25 m/s per axis) cannot follow a boat this fast: at 0.4 m/s it lost
    it after 28 s and returned; with its limit raised to 0.6 m/s it landed 0.85-1.16 m behind
    the deck centre (measured). Faster boats need a wider fence and a higher cap
    (docs/SAFETY.md)."""
    stub_sets, app_sets = FLAVOURS[flavour]
    stub = stub_factory(
        camera=True,
        sets={**stub_sets, "boat.motion": "straight", "boat.speed_m_s": "0.5"},
        autopilot=flavour,
    )
    with fly(tmp_path, stub, {**app_sets, "controller.kind": "track"}) as app:
        code = app.wait_exit(150)
    snap = stub.snapshot()
    assert code == 0, app.output()[-3000:]
    assert snap["outcome"] == "touchdown_deck", snap["final_touchdown"]
    assert not snap["armed"]
    track = snap["track"]
    boat_moved = math.dist(track[0]["boat_ne_m"], track[-1]["boat_ne_m"])
    assert boat_moved > 8.0, f"the boat moved only {boat_moved:.1f} m"
    summary = app.summary()
    assert summary["outcome"] == "landed"
    assert summary["controller"]["kind"] == "track", summary["controller"]
    assert snap["final_touchdown"]["error_m"] < 0.6, snap["final_touchdown"]
    print(
        f"moving boat: touchdown error {snap['final_touchdown']['error_m']:.2f} m, "
        f"deck_x {snap['final_touchdown']['deck_x_m']:.2f} m, boat moved {boat_moved:.1f} m"
    )


@pytest.mark.timeout(180)
@pytest.mark.parametrize("flavour", run_flavour("camera blackout"))
def test_camera_blackout_mid_descent_climbs_then_lands_or_aborts_safely(
    tmp_path: Path, stub_factory: StubFactory, flavour: str
) -> None:
    stub_sets, app_sets = FLAVOURS[flavour]
    stub = stub_factory(camera=True, sets=stub_sets, autopilot=flavour)
    with fly(tmp_path, stub, app_sets) as app:
        at = app.wait_tick("a descent below 4 m", descending_below(4.0), 90)
        stub.post_fault({"kind": "camera_blackout", "duration_s": 4.0})
        code = app.wait_exit(120)
        if code == 3:  # handed over to the autopilot: it lands by itself
            wait_stub(stub, "disarmed", disarmed, 60)
    snap = stub.snapshot()
    assert_safe_end(snap)
    after = [t for t in app.ticks() if t["t"] > at["t"]]
    reacted = {t["action"] for t in after}
    assert "climb_search" in reacted or "hold" in reacted, reacted
    assert any(t["rule"] == "camera" for t in after), "the camera rule decided during the blackout"
    summary = app.summary()
    if code == 0:
        assert snap["outcome"] == "touchdown_deck"
        assert summary["outcome"] == "landed"
    else:
        assert code == 3, app.output()[-3000:]
        assert summary["outcome"] == "aborted_safe"
    print(f"camera blackout: exit {code}, {snap['outcome']}, app reacted with {sorted(reacted)}")


@pytest.mark.timeout(150)
@pytest.mark.parametrize("flavour", run_flavour("geofence"))
def test_the_geofence_returns_before_the_breach(
    tmp_path: Path, stub_factory: StubFactory, flavour: str
) -> None:
    """A 3 m fence around home and the boat's centre 3.6 m out: the app tracks toward it. With
    ``fence_margin_m`` 0 the soft layer (the clamp on proposals) aims to stop right at the
    fence, and the vehicle's velocity lag carries its measured motion past that: the hard
    layer predicts the breach from the measured motion and hands over to RETURN. (With the
    default 1 m margin the clamp alone keeps the vehicle 1 m inside and nothing returns; a
    wind gust in the stub would have to be about 20 m/s to move it 1.6 m/s.) The autopilot's
    RTL lands at home. Ground truth: inside the fence when the autopilot switched to RTL."""
    fence_m = 3.0
    stub_sets, app_sets = FLAVOURS[flavour]
    stub = stub_factory(camera=True, sets=stub_sets, autopilot=flavour)
    with fly(
        tmp_path,
        stub,
        {**app_sets, "safety.fence_radius_m": str(fence_m), "safety.fence_margin_m": "0"},
    ) as app:
        code = app.wait_exit(90)
    snap = stub.snapshot()
    assert code == 3, app.output()[-3000:]
    assert snap["outcome"] == "touchdown_pad", snap["final_touchdown"]
    assert not snap["armed"]
    handovers = [e for e in app.events() if e["kind"] == "handover"]
    assert handovers and handovers[0]["action"] == "return", handovers
    assert handovers[0]["reason"].startswith("geofence: would stop"), handovers[0]
    rtl = RETURN_MODE[flavour]
    assert any(e["kind"] == "mode" and e["mode"] == rtl for e in snap["events"])
    first_return = next(t for t in app.ticks() if t["action"] == "return")
    assert radius(first_return["ned"]) < fence_m, "handed over before the breach"
    # Ground truth at the autopilot's switch to RTL: inside. The hard layer fires when the
    # predicted stop reaches the fence, so by design the vehicle stops at about the fence; the
    # 0.2 m is the difference between the prediction's braking model and the vehicle's.
    rtl_t = next(e["t_s"] for e in snap["events"] if e["kind"] == "mode" and e["mode"] == rtl)
    at_rtl = min(snap["track"], key=lambda p: abs(p["t_s"] - rtl_t))
    assert radius(at_rtl["vehicle_ned_m"]) < fence_m, at_rtl
    worst = max(radius(p["vehicle_ned_m"]) for p in snap["track"])
    assert worst < fence_m + 0.2, f"the vehicle went {worst:.2f} m from home"
    print(
        f"geofence: handed over at {radius(first_return['ned']):.2f} m, "
        f"furthest {worst:.2f} m (fence {fence_m:g} m)"
    )


@pytest.mark.timeout(150)
def test_the_pilot_taking_over_stops_the_app_commanding(
    tmp_path: Path, stub_factory: StubFactory
) -> None:
    stub = stub_factory(camera=True, sets=STUB_SETS)
    with fly(tmp_path, stub) as app:
        app.wait_tick("a descent below 4.5 m", descending_below(4.5), 90)
        stub.post_fault({"kind": "pilot_mode", "mode": "POSCTL"})
        code = app.wait_exit(30)
    assert code == 3, app.output()[-3000:]
    at_exit = stub.snapshot()
    time.sleep(2.0)
    later = stub.snapshot()
    # Ground truth: from the pilot's switch on, the vehicle stayed in POSCTL (nobody switched it
    # back to OFFBOARD or anywhere else), and nothing more arrived after the app had exited.
    switch = [e for e in mode_events(later) if e["mode"] == "POSCTL"]
    assert switch, mode_events(later)
    assert [e for e in mode_events(later) if e["t_s"] > switch[0]["t_s"]] == []
    assert later["autopilot"]["mode"] == "POSCTL"
    assert later["autopilot"]["setpoints"] == at_exit["autopilot"]["setpoints"]
    offboard_before = at_exit["autopilot"]["setpoints"]["in_offboard"]
    # The app's side: released at once, and not one commanding tick after the release.
    ticks = app.ticks()
    release = next(i for i, t in enumerate(ticks) if t["action"] == "release")
    assert ticks[release]["mode"] == "POSCTL"
    assert all(t["setpoint"] is None for t in ticks[release + 1 :])
    summary = app.summary()
    assert summary["outcome"] == "aborted_safe" and "pilot" in summary["reason"], summary
    last_sp = later["autopilot"]["setpoints"]["last_t_s"]
    print(
        f"pilot: POSCTL at {switch[0]['t_s']:.2f} s sim, last setpoint at {last_sp:.2f} s sim "
        f"(MAVSDK resends until the app exits), {offboard_before} followed in offboard"
    )
    # The pilot brings it home; the flight must end disarmed.
    stub.post_fault({"kind": "pilot_mode", "mode": "RTL"})
    snap = wait_stub(stub, "disarmed after RTL", disarmed, 60)
    assert snap["outcome"] == "touchdown_pad"
    assert snap["autopilot"]["setpoints"]["in_offboard"] == offboard_before


@pytest.mark.timeout(180)
@pytest.mark.parametrize("flavour", run_flavour("same-id vehicle"))
def test_a_second_vehicle_with_the_same_id_is_never_taken_for_a_landing(
    tmp_path: Path, stub_factory: StubFactory, flavour: str
) -> None:
    """A second stub with our vehicle's system id appears mid-descent, disarmed on the ground
    (MAVSDK merges both into one System). Before: the app took its "disarmed, landed" for a
    touchdown on the deck and exited 0 while the vehicle hovered at 9–11 m. Now its telemetry
    conflicts (positions that jump, armed/mode flip-flopping): the app holds and never claims a
    landing; the pilot then brings the vehicle home."""
    stub_sets, app_sets = FLAVOURS[flavour]
    stub = stub_factory(camera=True, sets=stub_sets, autopilot=flavour)
    with fly(tmp_path, stub, app_sets) as app:
        app.wait_tick("a descent below 5 m", descending_below(5.0), 90)
        intruder = stub_factory(
            "--sysid",
            str(stub.sysid),
            "--mavlink",
            f"udpout:127.0.0.1:{stub.port}",
            autopilot=flavour,
        )
        code = app.wait_exit(60)
    intruder.stop()
    assert code != 0, app.output()[-3000:]
    assert app.summary()["outcome"] != "landed", app.summary()
    assert app.summary()["telemetry_conflicts"] > 0, "the conflicts are in the summary"
    snap = stub.snapshot()
    assert snap["outcome"] != "touchdown_deck" or snap["armed"] is False
    ticks = app.ticks()
    assert any(t["rule"] == "conflict" for t in ticks), "the app saw the conflict"
    assert not any(t["action"] == "disarm" for t in ticks)
    stub.post_fault({"kind": "pilot_mode", "mode": "RTL"})
    snap = wait_stub(stub, "disarmed after RTL", disarmed, 90)
    assert_safe_end(snap)


@pytest.mark.timeout(150)
@pytest.mark.parametrize("flavour", run_flavour("malformed MAVLink"))
def test_malformed_mavlink_at_the_apps_port_is_not_a_lost_link(
    tmp_path: Path, stub_factory: StubFactory, flavour: str
) -> None:
    """2,000 cut or mutated frames sent to the app's port mid-descent. Before the link guard
    they desynchronised MAVSDK's parser, the vehicle's heartbeats were swallowed and the app
    abandoned the landing ("link lost: no heartbeat for 2.5 s", 2 of 2 runs). Now they are
    dropped before MAVSDK and the landing goes on to the deck."""
    stub_sets, app_sets = FLAVOURS[flavour]
    stub = stub_factory(camera=True, sets=stub_sets, autopilot=flavour)
    with fly(tmp_path, stub, app_sets) as app:
        app.wait_tick("a descent below 5 m", descending_below(5.0), 90)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as fuzzer:
            for datagram in malformed_mavlink(stub.sysid, 2000, seed=1):
                fuzzer.sendto(datagram, ("127.0.0.1", stub.port))
                time.sleep(0.002)
        code = app.wait_exit(90)
        snap = wait_stub(stub, "disarmed", disarmed, 30)
    assert code == 0, app.output()[-3000:]
    assert snap["outcome"] == "touchdown_deck"
    assert not any(t["rule"] == "link" for t in app.ticks())
    assert "malformed datagrams dropped" in app.output()


@pytest.mark.timeout(150)
@pytest.mark.parametrize("flavour", run_flavour("SIGINT"))
def test_sigint_mid_descent_leaves_the_vehicle_safe(
    tmp_path: Path, stub_factory: StubFactory, flavour: str
) -> None:
    stub_sets, app_sets = FLAVOURS[flavour]
    stub = stub_factory(camera=True, sets=stub_sets, autopilot=flavour)
    with fly(tmp_path, stub, app_sets) as app:
        app.wait_tick("a descent below 4 m", descending_below(4.0), 90)
        app.proc.send_signal(signal.SIGINT)
        code = app.wait_exit(APP_STOP_S)
    assert code == 3, app.output()[-3000:]
    safe = [e for e in app.events() if e["kind"] == "safe_state"]
    assert len(safe) == 1 and safe[0]["reason"] == "stopped by signal", safe
    action = safe[0]["action"]
    assert action in ("return", "land"), safe  # in the air: return; over the deck: land
    snap = wait_stub(stub, "disarmed", disarmed, 60)
    assert_safe_end(snap)
    wanted = {"return": RETURN_MODE[flavour], "land": LAND_MODE[flavour]}[action]
    assert any(e["mode"] == wanted for e in mode_events(snap)), mode_events(snap)
    if action == "return":
        assert snap["outcome"] == "touchdown_pad"
    assert app.summary()["outcome"] == "aborted_safe"


@pytest.mark.timeout(180)
def test_a_killed_app_leaves_px4_holding_and_its_log_readable(
    tmp_path: Path, stub_factory: StubFactory
) -> None:
    """SIGKILL mid-descent: nothing is handed over. With ``COM_OBL_RC_ACT`` 5 (as the preflight
    demands; PX4's default 0 was a blind descent into the water on real PX4, docs/FACTS.md §7)
    PX4's offboard-loss failsafe holds where the vehicle is once ``COM_OF_LOSS_T`` (1 s) has
    passed; then the pilot brings it home. The flight log parses up to the kill."""
    stub = stub_factory(camera=True, sets=STUB_SETS)
    with fly(tmp_path, stub) as app:
        app.wait_tick("a descent below 5 m", descending_below(5.0), 90)
        app.proc.kill()
        app.proc.wait(timeout=10)
    killed = stub.snapshot()
    ticks = assert_log_survived_a_sigkill(app)
    assert ticks and ticks[-1]["height_m"] < 5.0, "the log reaches the descent it was killed in"
    time.sleep(6.0)  # wall time: the stub runs in real time; the failsafe fires after 1 s
    held = stub.snapshot()
    after = [e for e in mode_events(held) if e["t_s"] > killed["sim_time_s"]]
    assert after and after[0]["mode"] == "AUTO_LOITER", after
    assert held["armed"] and held["outcome"] == "airborne", "holding in the air, not landing"
    track = [p for p in held["track"] if p["t_s"] > after[0]["t_s"] + 1.0]
    assert track, "the hold lasted"
    heights = [-p["vehicle_ned_m"][2] for p in track]
    assert max(heights) - min(heights) < 0.5, f"height held: {min(heights):.2f}-{max(heights):.2f}"
    drift = math.dist(track[0]["vehicle_ned_m"][:2], track[-1]["vehicle_ned_m"][:2])
    assert drift < 0.5, f"position held: drifted {drift:.2f} m"
    stub.post_fault({"kind": "pilot_mode", "mode": "RTL"})
    snap = wait_stub(stub, "disarmed after RTL", disarmed, 90)
    assert_safe_end(snap)
    print(f"killed at {killed['sim_time_s']:.1f} s (sim): {[e['mode'] for e in after]}")


@pytest.mark.timeout(180)
def test_link_loss_mid_descent_ends_safe(tmp_path: Path, stub_factory: StubFactory) -> None:
    """Nothing passes either way for 7 s. The autopilot is set up as the preflight asks
    (``NAV_DLL_ACT`` 2: return on data-link loss after ``COM_DL_LOSS_T`` 5 s, the smallest PX4
    accepts); its offboard-loss failsafe (``COM_OF_LOSS_T`` 1 s → ``COM_OBL_RC_ACT`` 5,
    Hold, as the preflight demands) acts first. The app notices the loss (HOLD), its commands
    time out, and its shutdown RETURN too; 7 s puts the link's return inside the app's old HOLD
    fallback, which used to override the autopilot's RTL with a hover before exiting (fixed in
    handover.py).
    The vehicle must never be taken back to OFFBOARD, nor weakened once it returns."""
    stub = stub_factory(
        camera=True,
        sets={**STUB_SETS, "params.NAV_DLL_ACT": "2", "params.COM_DL_LOSS_T": "5"},
    )
    with fly(tmp_path, stub) as app:
        app.wait_tick("a descent below 4.5 m", descending_below(4.5), 90)
        stub.post_fault({"kind": "link_cut", "duration_s": 7.0})
        code = app.wait_exit(90)
        snap = wait_stub(stub, "disarmed", disarmed, 60)
    assert code == 3, app.output()[-3000:]
    assert_safe_end(snap)
    assert snap["outcome"] == "touchdown_pad"
    cut_t = next(e["t_s"] for e in snap["events"] if e["kind"] == "fault")
    disarm_t = next(e["t_s"] for e in snap["events"] if e["kind"] == "disarmed")
    # Once disarmed, PX4 (and the stub) returns to OFFBOARD by itself when a failsafe had
    # interrupted it and no mode command got through (docs/FACTS.md §7): judge the flight.
    after = [e["mode"] for e in mode_events(snap) if cut_t <= e["t_s"] < disarm_t]
    assert after and after[0] in ("POSCTL", "AUTO_LOITER"), after  # offboard loss: hold
    assert "OFFBOARD" not in after, after
    assert "AUTO_RTL" in after, after
    returning = after[after.index("AUTO_RTL") :]
    assert set(returning) <= {"AUTO_RTL", "AUTO_LAND"}, f"weakened after the return: {after}"
    ticks = app.ticks()
    assert any(t["rule"] == "link" for t in ticks), "the app noticed the link loss"
    print(f"link loss: exit {code}, {snap['outcome']}, modes after the cut {after}")


@pytest.mark.timeout(180)
def test_a_link_cut_in_the_final_descent_lands_on_the_deck_without_the_pilot(
    tmp_path: Path, stub_factory: StubFactory
) -> None:
    """Fault campaign flight 176 (``--seed 2027 --only 176``): a 5 s cut at 1.3 m. The app's
    LAND is lost in the cut; PX4's offboard-loss failsafe holds (``COM_OBL_RC_ACT`` 5). When
    the link is back, that HOLD is the autopilot's, not a pilot's (safety/pilot.py): the app
    sends its LAND again and the vehicle lands on the deck. It used to release, taking the
    failsafe's HOLD for the pilot, and leave the vehicle hovering over the deck."""
    stub = stub_factory(camera=True, sets=STUB_SETS)
    with fly(tmp_path, stub) as app:
        app.wait_tick("the final descent", descending_below(1.3), 90)
        stub.post_fault({"kind": "link_cut", "duration_s": 5.0})
        code = app.wait_exit(90)
        snap = wait_stub(stub, "disarmed", disarmed, 60)
    events = app.events()
    assert code == 3, app.output()[-3000:]
    assert_safe_end(snap)
    assert snap["outcome"] == "touchdown_deck", mode_events(snap)
    assert not any("pilot override" in str(e.get("reason", "")) for e in events), events[-5:]
    assert any(e["kind"] == "handover_resent" and e["action"] == "land" for e in events)
    modes = [e["mode"] for e in mode_events(snap)]
    assert "AUTO_LOITER" in modes and modes.index("AUTO_LAND") > modes.index("AUTO_LOITER")


@pytest.mark.timeout(180)
def test_an_uplink_cut_in_the_final_descent_lands_on_the_deck_without_the_pilot(
    tmp_path: Path, stub_factory: StubFactory
) -> None:
    """Fault campaign flight 126 (``--seed 2414 --kinds v3 --only 126``, ``mavlink_fuzz``): the
    app's setpoints stopped reaching the vehicle while its telemetry came through (cut frames at
    the autopilot's port splice into the next datagram). PX4's offboard-loss failsafe held at
    0.74 m and the app, seeing no gap, took the HOLD for a pilot and released. A one-way cut
    of 3 s at 1.3 m does the same, deterministically. Now PX4's "Failsafe activated" tells the
    app the HOLD is the failsafe's (safety/pilot.py): over the deck it lands, resending its
    LAND once commands get through."""
    stub = stub_factory(camera=True, sets=STUB_SETS)
    with fly(tmp_path, stub) as app:
        app.wait_tick("the final descent", descending_below(1.3), 90)
        stub.post_fault({"kind": "uplink_cut", "duration_s": 3.0})
        code = app.wait_exit(90)
        snap = wait_stub(stub, "disarmed", disarmed, 60)
    events = app.events()
    assert code == 3, app.output()[-3000:]
    assert_safe_end(snap)
    assert snap["outcome"] == "touchdown_deck", mode_events(snap)
    assert not any("pilot override" in str(e.get("reason", "")) for e in events), events[-5:]
    modes = [e["mode"] for e in mode_events(snap)]
    assert "AUTO_LOITER" in modes and modes.index("AUTO_LAND") > modes.index("AUTO_LOITER")
    ticks = app.ticks()
    assert any("announced" in str(t.get("reason", "")) for t in ticks), ticks[-3:]
    print(f"uplink cut: exit {code}, {snap['outcome']}, modes {modes[-4:]}")


# -- check, and a bad config -------------------------------------------------------------------
@pytest.mark.timeout(60)
def test_check_passes_against_a_healthy_stub(tmp_path: Path, stub_factory: StubFactory) -> None:
    stub = stub_factory(camera=True, sets=SAFE_PARAMS)
    with flightapp(tmp_path, "check", f"udpin://127.0.0.1:{stub.port}", stub.camera_url) as app:
        code = app.wait_exit(45)
    assert code == 0, app.output()[-3000:]
    assert "check passed" in app.output()
    snap = stub.snapshot()
    assert snap["outcome"] == "never_flew" and not snap["armed"]
    checks = [e for e in app.events() if e["kind"] == "check"]
    assert [e["result"] for e in checks] == ["passed"]
    assert not any(e["kind"] == "phase" and e["to"] == "arm" for e in app.events())


@pytest.mark.timeout(90)
def test_check_refuses_px4s_default_offboard_loss_action_and_fix_sets_it(
    tmp_path: Path, stub_factory: StubFactory
) -> None:
    """A stub with PX4's defaults: ``COM_OBL_RC_ACT`` 0 would descend blind over the water if
    the app died (docs/FACTS.md §7). ``check`` refuses it (exit 4, naming the parameter and the
    safe values); ``check --fix`` sets 5 (Hold) and passes; nothing is ever armed."""
    stub = stub_factory(camera=True)
    url = f"udpin://127.0.0.1:{stub.port}"
    with flightapp(tmp_path, "check", url, stub.camera_url, name="refused") as app:
        code = app.wait_exit(45)
    assert code == 4, app.output()[-3000:]
    assert "COM_OBL_RC_ACT = 0" in app.output() and "5 (Hold)" in app.output()
    with flightapp(tmp_path, "check", url, stub.camera_url, name="fixed", extra=["--fix"]) as app:
        code = app.wait_exit(45)
    assert code == 0, app.output()[-3000:]
    fixes = [e for e in app.events() if e["kind"] == "failsafe_fix"]
    assert fixes and fixes[0]["COM_OBL_RC_ACT"] == 5
    snap = stub.snapshot()
    assert snap["outcome"] == "never_flew" and not snap["armed"]


@pytest.mark.timeout(90)
def test_check_and_land_refuse_an_unhealthy_autopilot(
    tmp_path: Path, stub_factory: StubFactory
) -> None:
    stub = stub_factory(
        camera=True, sets={"faults": "[{at_s: 0, kind: position_loss, duration_s: 60}]"}
    )
    for command in ("check", "land"):
        with flightapp(
            tmp_path,
            command,
            f"udpin://127.0.0.1:{stub.port}",
            stub.camera_url,
            {"vehicle.health_timeout_s": "3"},
            name=command,
        ) as app:
            code = app.wait_exit(45)
        assert code == 4, app.output()[-3000:]
        # check: a "refused" event; land: the mission's own result (and summary) says refused
        refused = [
            e
            for e in app.events()
            if e["kind"] == "refused" or (e["kind"] == "result" and e["outcome"] == "refused")
        ]
        assert len(refused) == 1 and "health" in refused[0]["reason"], app.events()
        assert not any(e["kind"] == "phase" and e["to"] == "arm" for e in app.events())
    snap = stub.snapshot()
    assert snap["outcome"] == "never_flew" and not snap["armed"]
    assert not any(e["kind"] == "armed" for e in snap["events"])


@pytest.mark.parametrize(
    ("key", "value", "named"),
    [
        ("mission.control_rate_hz", "5", "mission.control_rate_hz"),
        ("safety.fence_radius_m", "-1", "fence_radius_m"),
        ("mission.takeof_alt_m", "6", "takeof_alt_m"),
    ],
)
@pytest.mark.timeout(60)
def test_land_with_a_bad_config_exits_2_without_connecting(
    tmp_path: Path, key: str, value: str, named: str
) -> None:
    """The vehicle URL points at a socket of ours: a connection attempt would send to it."""
    port = free_udp_port()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as listener:
        listener.bind(("127.0.0.1", port))
        listener.settimeout(1.0)
        with flightapp(tmp_path, "land", f"udpout://127.0.0.1:{port}", None, {key: value}) as app:
            code = app.wait_exit(45)
        assert code == 2, app.output()
        assert named in app.output()
        assert not app.log_root.exists(), "no flight log: nothing was started"
        with pytest.raises(TimeoutError):
            listener.recv(65535)


# -- ArduCopter: arming after a landing, the GCS failsafe (docs/FACTS.md §7) --------------------
def ardupilot_url(stub: StubProcess) -> str:
    return f"udpin://127.0.0.1:{stub.port}"


def brake_events(snap: dict[str, Any], after_t_s: float = -math.inf) -> list[dict[str, Any]]:
    return [
        e
        for e in snap["events"]
        if e["kind"] == "mode" and e["mode"] == "BRAKE" and e["t_s"] > after_t_s
    ]


@pytest.mark.timeout(300)
def test_arducopter_after_an_rtl_handover_checks_arms_through_guided_and_lands_again(
    tmp_path: Path, stub_factory: StubFactory
) -> None:
    """Issue 12: after a flight that ended in RTL (every handover of ours, every ArduCopter
    failsafe) the next ``land`` used to fail in 2 s (MAVSDK's arm selected BRAKE, "Arm: BRAKE
    mode not armable") and exit 3 with nothing armed, and ``check`` passed. Now: a SIGINT
    mid-descent returns (RTL lands at home, disarmed in RTL); ``check`` selects GUIDED and
    passes; the next ``land`` arms there and lands on the deck. BRAKE is never selected on the
    ground."""
    stub = stub_factory(camera=True, sets=ARDUPILOT_STUB_SETS, autopilot="ardupilot")
    with fly(tmp_path, stub, ARDUPILOT_APP_SETS, name="first") as app:
        app.wait_tick("a descent below 5.5 m", descending_below(5.5), 90)
        app.proc.send_signal(signal.SIGINT)
        code = app.wait_exit(APP_STOP_S)
    assert code == 3, app.output()[-3000:]
    snap = wait_stub(stub, "disarmed at home", disarmed, 90)
    assert snap["outcome"] == "touchdown_pad", snap["final_touchdown"]
    assert snap["autopilot"]["mode"] in ("RTL", "LAND"), "ArduCopter stays in its landing mode"
    landed_t = snap["sim_time_s"]
    url = ardupilot_url(stub)
    with flightapp(
        tmp_path, "check", url, stub.camera_url, ARDUPILOT_APP_SETS, name="check"
    ) as app:
        code = app.wait_exit(45)
    assert code == 0, app.output()[-3000:]
    moved = [e for e in app.events() if e["kind"] == "arming_mode"]
    assert [(e["frm"], e["to"]) for e in moved] in (
        [("RETURN_TO_LAUNCH", "OFFBOARD")],
        [("LAND", "OFFBOARD")],
    ), moved
    assert stub.snapshot()["autopilot"]["mode"] == "GUIDED"
    with fly(tmp_path, stub, ARDUPILOT_APP_SETS, name="second") as app:
        code = app.wait_exit(120)
    snap = stub.snapshot()
    assert code == 0, app.output()[-3000:]
    assert snap["outcome"] == "touchdown_deck", snap["final_touchdown"]
    assert not snap["armed"]
    assert brake_events(snap, after_t_s=landed_t) == [], "no BRAKE on the way to the next arm"
    assert snap["autopilot"]["mode"] == "GUIDED", "our own landing leaves it armable"


@pytest.mark.timeout(120)
def test_check_refuses_arducopters_default_gcs_failsafe_and_fix_makes_it_hear_the_app(
    tmp_path: Path, stub_factory: StubFactory
) -> None:
    """ArduCopter's defaults: ``FS_GCS_ENABLE`` 0, and ``MAV_GCS_SYSID`` 255, which the app
    (here id 250) is not: either way a dead app leaves the copter hovering in GUIDED for ever
    (docs/FACTS.md §7). ``check`` refuses both (exit 4, each named with the safe values);
    ``check --fix`` sets the failsafe to RTL and ``MAV_GCS_SYSID`` to the app's id, then passes.
    Nothing is armed."""
    app_sets = {**ARDUPILOT_APP_SETS, "vehicle.system_id": "250"}
    stub = stub_factory(
        camera=True, sets={"boat.north_m": "3", "boat.east_m": "2"}, autopilot="ardupilot"
    )
    url = ardupilot_url(stub)
    with flightapp(tmp_path, "check", url, stub.camera_url, app_sets, name="refused") as app:
        code = app.wait_exit(45)
    out = app.output()
    assert code == 4, out[-3000:]
    assert "FS_GCS_ENABLE = 0 (Disabled" in out and "1 (RTL)" in out
    assert "MAV_GCS_SYSID = 255 but the app's system id is 250" in out
    extra = ["--fix"]
    with flightapp(tmp_path, "check", url, stub.camera_url, app_sets, "fixed", extra) as app:
        code = app.wait_exit(45)
    assert code == 0, app.output()[-3000:]
    fixes = [e for e in app.events() if e["kind"] == "failsafe_fix"]
    assert fixes and fixes[0]["FS_GCS_ENABLE"] == 1 and fixes[0]["MAV_GCS_SYSID"] == 250
    snap = stub.snapshot()
    assert snap["autopilot"]["params"]["MAV_GCS_SYSID"] == 250
    assert snap["autopilot"]["params"]["FS_GCS_ENABLE"] == 1
    assert snap["outcome"] == "never_flew" and not snap["armed"]


@pytest.mark.timeout(180)
def test_arducopters_gcs_failsafe_returns_the_copter_when_the_app_is_killed(
    tmp_path: Path, stub_factory: StubFactory
) -> None:
    """SIGKILL mid-descent (no handover at all). With the ids matched, as the preflight demands,
    ArduCopter hears the app's heartbeat stop: its GUIDED velocity times out (``GUID_TIMEOUT``)
    and then "GCS Failsafe" (``FS_GCS_TIMEOUT`` 5 s) selects RTL, which lands at home. Measured
    on real ArduCopter SITL: 4.3 s after the kill; with the ids unmatched it hovered for ever."""
    stub = stub_factory(camera=True, sets=ARDUPILOT_STUB_SETS, autopilot="ardupilot")
    with fly(tmp_path, stub, ARDUPILOT_APP_SETS) as app:
        app.wait_tick("a descent below 5 m", descending_below(5.0), 90)
        app.proc.kill()
        app.proc.wait(timeout=10)
    killed_t = stub.snapshot()["sim_time_s"]
    ticks = assert_log_survived_a_sigkill(app)
    assert ticks and ticks[-1]["height_m"] < 5.0, "the log reaches the descent it was killed in"
    snap = wait_stub(stub, "disarmed at home", disarmed, 120)
    assert_safe_end(snap)
    assert snap["outcome"] == "touchdown_pad"
    failsafes = [e for e in snap["events"] if e["kind"] == "failsafe" and e["t_s"] > killed_t]
    assert failsafes and failsafes[0]["text"] == "GCS Failsafe", failsafes
    assert failsafes[0]["t_s"] - killed_t < 8.0, "within FS_GCS_TIMEOUT (5 s) of the last beat"
    after = [e["mode"] for e in snap["events"] if e["kind"] == "mode" and e["t_s"] > killed_t]
    assert after and after[0] == "RTL", after
    print(f"GCS failsafe {failsafes[0]['t_s'] - killed_t:.1f} s (sim) after the kill; {after}")
