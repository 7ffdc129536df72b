"""The stub's parts without a flight: CLI errors, PX4 param encoding, stream rates, the link."""

from __future__ import annotations

import json
import math
import select
import socket
from pathlib import Path

import pytest

from sitl_stub.__main__ import main
from sitl_stub.link import Endpoint, EndpointKind, UdpLink, parse_endpoint
from sitl_stub.modes import FlightMode
from sitl_stub.params import ParamError, ParamTable, ParamType, from_wire, wire_value
from sitl_stub.process import SYSID_COUNT, sysid_sequence
from sitl_stub.runner import Runner, RunOptions
from sitl_stub.scenario import ScenarioError, load_scenario
from sitl_stub.streams import StreamSchedule


@pytest.mark.parametrize(
    ("args", "named"),
    [
        (["--set", "boat.nort_m=3"], "boat.nort_m"),
        (["--set", "params.NO_SUCH_PARAM=1"], "NO_SUCH_PARAM"),
        (["--set", "params.COM_OBL_RC_ACT=9"], "COM_OBL_RC_ACT"),
        (["--set", "faults=[{at_s: 1, kind: pilot_mode, mode: SPORT}]"], "SPORT"),
        (["--set", "faults=[{at_s: 1, kind: link_loss, value: 2}]"], "faults.0: value"),
        (["--mavlink", "tcp:127.0.0.1:5760"], "tcp"),
        (["--sysid", "0"], "--sysid"),
    ],
)
def test_a_bad_option_exits_2_naming_the_key(
    args: list[str], named: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["--no-camera", *args]) == 2
    assert named in capsys.readouterr().err


def test_px4_int_params_travel_bytewise_in_the_float() -> None:
    wire = wire_value(ParamType.INT32, 1)
    assert wire == pytest.approx(1.4e-45, rel=0.01)  # what MAVSDK sends for set_param_int(1)
    assert from_wire(ParamType.INT32, wire) == 1
    assert wire_value(ParamType.REAL32, 2.5) == 2.5


def test_param_table_rejects_unknown_names_and_out_of_range_values() -> None:
    table = ParamTable()
    assert table.get("MIS_TAKEOFF_ALT") == 2.5 and table.get("COM_OF_LOSS_T") == 1.0
    assert table.name_at(table.index_of("NAV_DLL_ACT")) == "NAV_DLL_ACT"
    with pytest.raises(ParamError, match="NOPE"):
        table.get("NOPE")
    with pytest.raises(ParamError, match="COM_OBL_RC_ACT"):
        table.set("COM_OBL_RC_ACT", 8)
    with pytest.raises(ParamError):
        table.set("MPC_LAND_SPEED", math.nan)


def test_px4_custom_modes_round_trip() -> None:
    assert FlightMode.OFFBOARD.custom_mode == 393216
    assert FlightMode.AUTO_LOITER.custom_mode == 50593792
    assert FlightMode.from_main_sub(4, 3) == FlightMode.AUTO_LOITER
    assert FlightMode.from_main_sub(3, 7) == FlightMode.POSCTL  # sub ignored outside AUTO
    assert FlightMode.from_main_sub(4, 9) == FlightMode.AUTO_PRECLAND
    assert FlightMode.from_main_sub(4, 8) is None  # AUTO.FOLLOW_TARGET: not modelled
    assert FlightMode.from_name("hold") == FlightMode.AUTO_LOITER


def test_message_interval_off_default_and_custom() -> None:
    s = StreamSchedule({0, 33, 148})
    assert s.due(0.0) == [0, 33]  # 148 AUTOPILOT_VERSION is sent on request only
    assert s.interval_us(33) == 50_000
    assert s.set_interval(33, -1, 0.0) and s.interval_us(33) == -1
    assert s.set_interval(33, 500_000, 0.0) and s.interval_us(33) == 500_000
    assert s.set_interval(33, 0, 0.0) and s.interval_us(33) == 50_000
    assert not s.set_interval(999, 1000, 0.0)
    sent = sum(33 in s.due(t * 0.01) for t in range(100))
    assert 19 <= sent <= 21  # 20 Hz over one second


def test_endpoints_parse_and_udpin_replies_to_the_last_sender() -> None:
    assert parse_endpoint("udpout:127.0.0.1:14540") == Endpoint(
        EndpointKind.UDPOUT, "127.0.0.1", 14540
    )
    with pytest.raises(ValueError, match="port"):
        parse_endpoint("udpin:127.0.0.1:x")
    link = UdpLink(parse_endpoint("udpin:127.0.0.1:0"))
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as app:
        app.settimeout(2.0)
        app.sendto(b"hello", ("127.0.0.1", link.local_port))
        select.select([link], [], [], 2.0)
        assert link.receive(0.0) == [b"hello"]
        link.send(b"reply", 0.0)
        assert app.recvfrom(100)[0] == b"reply"
        link.cut(until_s=5.0)
        link.send(b"lost", 1.0)
        link.set_latency(0.5, until_s=10.0)
        link.send(b"late", 6.0)
        link.flush_delayed(6.4)
        link.flush_delayed(6.5)
        assert app.recvfrom(100)[0] == b"late"
        assert link.dropped == 1
    link.close()


def test_an_uplink_cut_loses_what_arrives_and_still_sends() -> None:
    """A one-way radio failure: the app's datagrams are lost, the vehicle's telemetry goes on."""
    link = UdpLink(parse_endpoint("udpin:127.0.0.1:0"))
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as app:
        app.settimeout(2.0)
        app.sendto(b"first", ("127.0.0.1", link.local_port))
        select.select([link], [], [], 2.0)
        assert link.receive(0.0) == [b"first"]
        link.cut_uplink(until_s=5.0)
        app.sendto(b"lost", ("127.0.0.1", link.local_port))
        select.select([link], [], [], 2.0)
        assert link.receive(1.0) == [] and link.dropped == 1
        link.send(b"telemetry", 1.0)
        assert app.recvfrom(100)[0] == b"telemetry"
        app.sendto(b"back", ("127.0.0.1", link.local_port))
        select.select([link], [], [], 2.0)
        assert link.receive(5.0) == [b"back"]
    link.close()


def test_runner_on_a_fake_clock_applies_faults_and_stops_at_the_time_limit(tmp_path: Path) -> None:
    scenario = load_scenario(
        None,
        {
            "time_limit_s": 3.0,
            "faults": [
                {"at_s": 1.0, "kind": "pilot_mode", "mode": "POSCTL"},
                {"at_s": 2.0, "kind": "battery_drain", "value": 0.5},
            ],
        },
    )
    fake_now = [0.0]

    def clock() -> float:
        fake_now[0] += 0.05  # every look at the clock moves it on: no real waiting
        return fake_now[0]

    options = RunOptions(
        endpoint=parse_endpoint("udpin:127.0.0.1:0"),
        camera=False,
        outcome_path=tmp_path / "outcome.json",
        log_json_path=tmp_path / "events.jsonl",
        warmup_s=0.0,
    )
    runner = Runner(scenario, options, clock=clock)
    assert runner.run() == 0
    record = json.loads((tmp_path / "outcome.json").read_text())
    assert record["stop_reason"] == "time limit 3 s"
    assert 3.0 <= record["sim_time_s"] < 3.1
    assert record["autopilot"]["mode"] == "POSCTL"
    assert record["battery_frac"] == pytest.approx(0.5, abs=0.01)
    kinds = [
        json.loads(line)["kind"] for line in (tmp_path / "events.jsonl").read_text().splitlines()
    ]
    assert kinds.count("fault") == 2


def test_a_boat_turn_fault_turns_the_boat_and_bad_ones_are_refused(tmp_path: Path) -> None:
    boat = {"motion": "straight", "speed_m_s": 1.0, "heading_deg": 0.0}
    turn = {"at_s": 1.0, "kind": "boat_turn", "value": 30.0, "duration_s": 3.0}
    scenario = load_scenario(None, {"time_limit_s": 6.0, "boat": boat, "faults": [turn]})
    fake_now = [0.0]

    def clock() -> float:
        fake_now[0] += 0.05
        return fake_now[0]

    options = RunOptions(
        endpoint=parse_endpoint("udpin:127.0.0.1:0"),
        camera=False,
        outcome_path=tmp_path / "outcome.json",
        warmup_s=0.0,
    )
    assert Runner(scenario, options, clock=clock).run() == 0
    track = json.loads((tmp_path / "outcome.json").read_text())["track"]
    heading = {round(p["t_s"], 1): p["boat_heading_deg"] for p in track}
    assert heading[1.0] == pytest.approx(0.0, abs=0.5)
    assert heading[2.5] == pytest.approx(45.0, abs=2.0)
    assert heading[5.0] == pytest.approx(90.0, abs=0.5)
    assert heading[5.9] == pytest.approx(90.0, abs=0.5)
    for bad, named in (
        ({"value": 0.0, "duration_s": 3.0}, "turn rate"),
        ({"value": 45.0, "duration_s": 3.0}, "turn rate"),
        ({"value": -10.0, "duration_s": 0.0}, "duration_s"),
    ):
        with pytest.raises(ScenarioError, match=named):
            load_scenario(None, {"faults": [{"at_s": 1.0, "kind": "boat_turn", **bad}]})


def test_latency_jitter_delays_each_packet_by_its_own_draw_and_reorders_them() -> None:
    link = UdpLink(parse_endpoint("udpin:127.0.0.1:0"), seed=3)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as app:
        app.settimeout(2.0)
        app.sendto(b"hello", ("127.0.0.1", link.local_port))
        select.select([link], [], [], 2.0)
        assert link.receive(0.0) == [b"hello"]
        link.set_latency(0.1, until_s=10.0, jitter_s=0.2)
        sent = [f"{i:03d}".encode() for i in range(60)]
        for i, data in enumerate(sent):
            link.send(data, 1.0 + 0.001 * i)  # 1 ms apart: far less than the jitter
        link.flush_delayed(1.0 + 0.099)  # nothing is due before 0.1 s after its sending
        app.settimeout(0.05)
        with pytest.raises(TimeoutError):
            app.recvfrom(100)
        link.flush_delayed(1.0 + 0.06 + 0.3)  # everything is due by 0.3 s
        app.settimeout(2.0)
        got = [app.recvfrom(100)[0] for _ in sent]
    link.close()
    assert sorted(got) == sent
    assert got != sent, "packets 1 ms apart with 0-200 ms of jitter reorder"
    with pytest.raises(ScenarioError, match="jitter_s"):
        load_scenario(
            None, {"faults": [{"at_s": 1, "kind": "link_loss", "value": 0.1, "jitter_s": 0.1}]}
        )


def _ids(env: dict[str, str], pid: int, n: int) -> list[int]:
    seq = sysid_sequence(env, pid)
    return [2 + next(seq) % SYSID_COUNT for _ in range(n)]


@pytest.mark.parametrize("workers", [2, 3, 4])
def test_parallel_test_workers_never_share_a_system_id(workers: int) -> None:
    """``make test`` runs pytest-xdist workers side by side: their stubs' ids are disjoint,
    valid (2..241) and none of them is a ground station's (245, 255) or PX4's default (1)."""
    per_worker = SYSID_COUNT // workers
    ids = [
        _ids(
            {"PYTEST_XDIST_WORKER": f"gw{k}", "PYTEST_XDIST_WORKER_COUNT": str(workers)},
            4242 + k,
            per_worker,
        )
        for k in range(workers)
    ]
    flat = [i for worker in ids for i in worker]
    assert len(set(flat)) == len(flat)
    assert min(flat) == 2 and max(flat) <= 241


def test_a_process_outside_xdist_starts_its_ids_from_its_pid() -> None:
    assert _ids({}, 1000, 3) == [2, 3, 4]
    assert _ids({}, 1117, 2) == [119, 120]
    # an unreadable worker variable is not trusted: the pid decides
    assert _ids({"PYTEST_XDIST_WORKER": "master", "PYTEST_XDIST_WORKER_COUNT": "2"}, 1000, 1) == [2]
    assert _ids({"PYTEST_XDIST_WORKER": "gw1", "PYTEST_XDIST_WORKER_COUNT": "0"}, 1000, 1) == [2]


def test_each_slow_flight_meets_both_flavours_over_runs(monkeypatch: pytest.MonkeyPatch) -> None:
    """``run_flavour`` (test_flights.py): one flavour per flight and run, drawn from the run's
    seed, both over a few runs; ``FLIGHTAPP_FLAVOURS`` overrides the draw."""
    from test_flights import run_flavour

    monkeypatch.delenv("FLIGHTAPP_FLAVOURS", raising=False)
    for name in ("moving boat", "geofence", "SIGINT"):
        drawn = set()
        for seed in range(12):
            monkeypatch.setenv("FLIGHTAPP_FLAVOUR_SEED", str(seed))
            (flavour,) = run_flavour(name)
            drawn.add(flavour)
            assert run_flavour(name) == [flavour], "the same run draws the same"
        assert drawn == {"px4", "ardupilot"}, name
    monkeypatch.setenv("FLIGHTAPP_FLAVOURS", "both")
    assert run_flavour("geofence") == ["px4", "ardupilot"]
    monkeypatch.setenv("FLIGHTAPP_FLAVOURS", "ardupilot")
    assert run_flavour("geofence") == ["ardupilot"]
    monkeypatch.setenv("FLIGHTAPP_FLAVOURS", "apm")
    with pytest.raises(ValueError, match="px4, ardupilot or both"):
        run_flavour("geofence")
