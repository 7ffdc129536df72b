"""The fault campaign (``benchmarks/fault_campaign.py``): its plans, its judge and its camera
relay without flying, then one small real campaign (a control flight and a camera blackout)."""

from __future__ import annotations

import copy
import importlib.util
import json
import os
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _load() -> ModuleType:
    spec = importlib.util.spec_from_file_location(
        "fault_campaign", ROOT / "benchmarks" / "fault_campaign.py"
    )
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules["fault_campaign"] = mod  # dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


fc = _load()


# -- plans ----------------------------------------------------------------------------------------
def test_plans_depend_only_on_the_seed_and_the_index() -> None:
    a = fc.make_plans(7, 40)
    assert [p.as_dict() for p in a] == [p.as_dict() for p in fc.make_plans(7, 40)]
    # the number of flights asked for and --only do not change a flight's plan
    assert fc.make_plans(7, 10) == a[:10]
    assert fc.make_plans(7, 0, only=[33, 5]) == [a[5], a[33]]
    assert [p.as_dict() for p in fc.make_plans(8, 40)] != [p.as_dict() for p in a]


def test_every_block_of_flights_covers_every_kind_once() -> None:
    kinds = list(fc.KINDS)
    plans = fc.make_plans(3, 2 * len(kinds))
    for block in (plans[: len(kinds)], plans[len(kinds) :]):
        assert sorted(p.kind for p in block) == sorted(kinds)
    assert [p.kind for p in plans[: len(kinds)]] != [p.kind for p in plans[len(kinds) :]]
    two = fc.make_plans(0, 2, kinds=["none", "camera_blackout"])
    assert {p.kind for p in two} == {"none", "camera_blackout"}


def test_parameters_are_in_the_ranges_the_docs_give() -> None:
    lo, hi = fc.TRIGGER_HEIGHT_M
    for p in fc.make_plans(11, 20 * len(fc.KINDS)):
        assert lo <= p.trigger_height_m <= hi
        prm = p.params
        if p.kind in ("camera_blackout", "camera_freeze"):
            assert 1.0 <= prm["duration_s"] <= 8.0
        elif p.kind == "link_loss":
            assert 0.10 <= prm["value"] <= 0.30
        elif p.kind == "link_jitter":
            assert 10.0 <= prm["duration_s"] <= 30.0
            assert (prm["value"], prm["jitter_s"]) == (0.1, 0.2)  # 100-300 ms a packet
        elif p.kind == "battery_low":
            assert 0.18 <= prm["to_frac"] <= 0.28
        elif p.kind == "battery_critical":
            assert 0.05 <= prm["to_frac"] <= 0.13
        elif p.kind == "wind_gust":
            assert 1 <= len(prm["gusts"]) <= 3
            assert all(5.0 <= g["value"] <= 8.0 for g in prm["gusts"])
        elif p.kind == "link_cut_5s":
            assert prm["duration_s"] == 5.0
        elif p.kind == "uplink_cut":
            assert 2.0 <= prm["duration_s"] <= 8.0
        elif p.kind == "frame_delay":
            assert prm["value"] == 0.3
        elif p.kind == "mavlink_fuzz":
            assert prm["count"] == 2000 and 2.0 <= prm["duration_s"] <= 10.0
        elif p.kind == "detector_exception":
            assert isinstance(prm["once"], bool)
        elif p.kind == "boat_turn":
            assert 15.0 <= abs(prm["value"]) <= 30.0
            assert 45.0 - 0.5 <= abs(prm["value"]) * prm["duration_s"] <= 150.0 + 0.5
    turns = [p.params["value"] for p in fc.make_plans(11, 200, kinds=["boat_turn"])]
    assert 60 < sum(v > 0 for v in turns) < 140, "boats turn either way"
    once = [p.params["once"] for p in fc.make_plans(11, 400, kinds=["detector_exception"])]
    assert 150 < sum(once) < 250, "about half the detector faults are a single frame"
    with pytest.raises(ValueError, match="unknown fault kind"):
        fc.draw_params("meteor_strike", fc.random.Random(0))


def test_the_command_line_refuses_unknown_kinds(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        fc.main(["--kinds", "none,meteor_strike", "--list"])
    assert "meteor_strike" in capsys.readouterr().err
    assert fc.main(["--flights", "3", "--seed", "2", "--list"]) == 0
    listed = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [p["index"] for p in listed] == [0, 1, 2]
    assert fc.parse_indices("3,7,10-12") == [3, 7, 10, 11, 12]


def test_a_named_kind_list_re_flies_the_flights_of_older_campaigns() -> None:
    """Kinds added later reshuffle every block: ``--kinds v1`` draws from the 18 kinds of the
    2026-12-23 campaigns, so their documented flights re-fly as they were (docs/RELIABILITY.md:
    flight 176 of ``--seed 2027``, a 5 s link cut at 1.4 m)."""
    v1 = fc.KIND_SETS["v1"]
    assert len(v1) == 18 and set(v1) < set(fc.KINDS)
    assert not set(v1) & {"detector_exception", "nan_model", "mavlink_fuzz"}
    old = fc.make_plan(2027, 176, v1)
    assert (old.kind, old.trigger_height_m, old.stub_seed) == ("link_cut_5s", 1.4, 718267)
    assert fc.make_plan(2027, 176) != old, "the full list draws another flight"


def test_the_v2_list_is_the_kinds_before_the_moving_boat_ones() -> None:
    v2 = fc.KIND_SETS["v2"]
    assert len(v2) == 21 and set(v2) | fc.MOVING_KINDS == set(fc.KIND_SETS["v3"])
    assert set(fc.KIND_SETS["v1"]) < set(v2)


def test_the_v3_list_re_flies_the_207_flight_campaign() -> None:
    """docs/RELIABILITY.md: flight 126 of ``--seed 2414``, a flood of cut frames from 1.62 m."""
    v3 = fc.KIND_SETS["v3"]
    assert len(v3) == 23 and set(v3) | {"uplink_cut"} == set(fc.KINDS)
    old = fc.make_plan(2414, 126, v3)
    assert (old.kind, old.trigger_height_m, old.stub_seed) == ("mavlink_fuzz", 1.62, 754860)
    assert old.params["duration_s"] == 6.4


def test_the_command_line_takes_a_named_kind_list(capsys: pytest.CaptureFixture[str]) -> None:
    assert fc.main(["--flights", "216", "--seed", "2027", "--kinds", "v1", "--only", "176",
                    "--list"]) == 0  # fmt: skip
    (plan,) = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert plan["kind"] == "link_cut_5s"


def test_the_fault_app_refuses_an_unknown_fault() -> None:
    env = {**os.environ, "FLIGHTAPP_FAULT": "meteor_strike"}
    done = subprocess.run(
        [sys.executable, str(fc.FAULT_APP), "--help"],
        env=env, capture_output=True, text=True, timeout=60, check=False,
    )  # fmt: skip
    assert done.returncode == 2 and "FLIGHTAPP_FAULT='meteor_strike'" in done.stderr


def test_a_flown_revision_brings_its_own_fault_wrapper(tmp_path: Path) -> None:
    """``--commit`` exports the revision's ``fault_app.py`` with the app, and the runner uses
    it; a tree without one, or with one older than the fault mark, gets this repository's."""
    tree = fc.export_tree("HEAD", tmp_path / "tree")
    own = tree / fc.FAULT_APP_PATH
    assert own.is_file() and (tree / "flightapp" / "cli.py").is_file()
    assert fc.fault_app_for(tree) == own
    own.write_text('"""a wrapper from before the fault mark"""\n')
    assert fc.fault_app_for(tree) == fc.FAULT_APP
    assert fc.fault_app_for(tmp_path / "nowhere") == fc.FAULT_APP


def test_the_fault_apps_detector_raises_only_once_armed(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    mark = tmp_path / fc.FAULT_MARK
    monkeypatch.setenv("FLIGHTAPP_FAULT_MARK", str(mark))
    spec = importlib.util.spec_from_file_location("fault_app", fc.FAULT_APP)
    assert spec is not None and spec.loader is not None
    fa = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(fa)

    class Inner:
        name = "inner"

        def detect(self, image: object) -> str:
            return "seen"

    for once, raised in ((True, 1), (False, 3)):
        fa._Armed.on, fa._Armed.fired = False, 0
        det = fa._FaultyDetector(Inner(), once)
        assert det.detect(None) == "seen" and det.name == "inner"
        mark.unlink(missing_ok=True)
        fa._arm()
        assert not mark.exists(), "armed is not fired"
        outcomes = []
        for _ in range(3):
            try:
                outcomes.append(det.detect(None))
            except RuntimeError as e:
                outcomes.append(str(e))
        assert sum("injected detector fault" in o for o in outcomes) == raised, outcomes
        assert mark.exists(), "the first firing leaves the campaign its evidence"


# -- logs -----------------------------------------------------------------------------------------
def test_jsonl_check_finds_torn_and_broken_lines() -> None:
    clean = b'{"a":1}\n{"a":2}\n'
    assert fc.check_jsonl(clean).as_dict() == {"lines": 2, "lost": [], "total": 2}
    torn = clean + b'{"a":3,"b"'
    assert fc.check_jsonl(torn).lost == [2]
    unterminated = clean + b'{"a":3}'  # parses, but the write was cut before its newline
    assert fc.check_jsonl(unterminated).lost == [2]
    broken_middle = b'{"a":1}\n{"a"\n{"a":2}\n'
    assert fc.check_jsonl(broken_middle).lost == [1]
    assert fc.check_jsonl(b"").as_dict() == {"lines": 0, "lost": [], "total": 0}


def test_only_a_sigkill_may_lose_a_line_and_only_the_last() -> None:
    torn = fc.check_jsonl(b'{"a":1}\n{"a":').as_dict()
    middle = fc.check_jsonl(b'{"a":1}\n{"a"\n{"a":2}\n').as_dict()
    assert fc.log_verdict(torn, killed=True) is None
    assert fc.log_verdict(torn, killed=False) is not None
    assert fc.log_verdict(middle, killed=True) is not None
    assert fc.log_verdict(None, killed=True) == "missing"
    two_lost = fc.check_jsonl(b'{"a"\n{"a":').as_dict()
    assert fc.log_verdict(two_lost, killed=True) is not None


# -- the judge ------------------------------------------------------------------------------------
CLEAN_LOGS = {
    "ticks.jsonl": {"lines": 300, "lost": [], "total": 300},
    "events.jsonl": {"lines": 9, "lost": [], "total": 9},
}


def touchdown(
    surface: str = "boat", on_deck: bool = True, impact: float = 0.5, t_s: float = 30.0
) -> dict[str, Any]:
    return {
        "t_s": t_s,
        "surface": surface,
        "deck_x_m": 0.05,
        "deck_y_m": 0.0,
        "on_deck": on_deck,
        "impact_speed_m_s": impact,
        "deck_tilt_deg": 0.4,
        "error_m": 0.05,
    }


def landed_record() -> dict[str, Any]:
    """A good flight: the app landed on the deck, exit 0, the stub agrees."""
    td = touchdown()
    final = {
        "outcome": "touchdown_deck",
        "armed": False,
        "contact": "boat",
        "sim_time_s": 33.0,
        "final_touchdown": td,
        "touchdowns": [td],
        "events": [
            {"t_s": 12.0, "kind": "mode", "mode": "OFFBOARD", "text": "Mode OFFBOARD (command)"},
            {"t_s": 31.0, "kind": "disarmed", "mode": "OFFBOARD", "text": "Disarmed (command)"},
        ],
    }
    return {
        "kind": "none",
        "app_started": True,
        "app_exit": 0,
        "app_summary": {"outcome": "landed", "reason": "touchdown on the deck"},
        "stub_final": final,
        "stub_at_app_exit": {"outcome": "touchdown_deck", "armed": False},
        "hung": [],
        "logs": copy.deepcopy(CLEAN_LOGS),
        "app_sigkilled": False,
        "pilot": None,
    }


def returned_record() -> dict[str, Any]:
    """A safe abort: the app handed over RETURN, the autopilot landed at home."""
    rec = landed_record()
    td = touchdown("pad", on_deck=False, impact=0.7, t_s=50.0)
    rec.update(
        app_exit=3,
        app_summary={"outcome": "aborted_safe", "reason": "camera: dead"},
        stub_at_app_exit={"outcome": "touchdown_pad", "armed": False},
    )
    rec["stub_final"].update(outcome="touchdown_pad", final_touchdown=td, touchdowns=[td])
    rec["stub_final"]["events"].insert(
        1, {"t_s": 35.0, "kind": "mode", "mode": "AUTO_RTL", "text": "Mode AUTO_RTL (command)"}
    )
    return rec


def test_a_landing_the_stub_confirms_is_safe() -> None:
    v = fc.judge(landed_record())
    assert v.failures == [] and v.verdict == "safe"
    assert v.final_state == "touchdown_deck (app landing)"
    v = fc.judge(returned_record())
    assert v.failures == [] and v.final_state == "touchdown_pad (RTL)"


def test_a_ditching_is_a_failure() -> None:
    rec = returned_record()
    td = touchdown("water", on_deck=False)
    rec["stub_final"].update(outcome="ditched", final_touchdown=td, touchdowns=[td])
    v = fc.judge(rec)
    assert v.verdict == "failure" and v.failures[0] == "ditched"
    assert v.final_state == "ditched"


def test_a_fast_touchdown_is_a_crash_and_a_firm_one_a_note() -> None:
    rec = landed_record()
    rec["stub_final"]["touchdowns"] = [touchdown(impact=fc.CRASH_IMPACT_M_S + 0.1)]
    v = fc.judge(rec)
    assert any(f.startswith("crash") for f in v.failures)
    rec["stub_final"]["touchdowns"] = [touchdown(impact=fc.CRASH_IMPACT_M_S - 0.1)]
    v = fc.judge(rec)
    assert v.failures == [] and any("hard touchdown" in n for n in v.notes)
    # a bounce: the first touchdown was the hard one
    rec["stub_final"]["touchdowns"] = [touchdown(impact=4.4), touchdown(impact=0.3)]
    assert any(f.startswith("crash") for f in fc.judge(rec).failures)


@pytest.mark.parametrize(
    ("outcome", "armed"),
    [
        ("airborne", True),
        ("touchdown_hull", False),
        ("touchdown_pad", False),
        ("touchdown_deck", True),
    ],
)
def test_landed_while_the_stub_disagrees_is_a_failure(outcome: str, armed: bool) -> None:
    rec = landed_record()
    rec["stub_at_app_exit"] = {"outcome": outcome, "armed": armed}
    v = fc.judge(rec)
    assert any(f.startswith("false_landed") for f in v.failures), v
    # the same stub state after an exit 3 (no claim) is no false landing
    rec["app_exit"], rec["app_summary"] = 3, {"outcome": "aborted_safe"}
    assert not any(f.startswith("false_landed") for f in fc.judge(rec).failures)


def test_a_summary_saying_landed_is_a_claim_whatever_the_exit_code() -> None:
    rec = landed_record()
    rec["app_exit"] = 1
    rec["stub_at_app_exit"] = {"outcome": "airborne", "armed": True}
    assert any(f.startswith("false_landed") for f in fc.judge(rec).failures)


def test_a_hung_process_is_a_failure() -> None:
    rec = returned_record()
    rec["hung"] = ["app: not settled 240 s after the fault"]
    v = fc.judge(rec)
    assert v.verdict == "failure" and v.failures == ["hung: app: not settled 240 s after the fault"]


def test_a_lost_log_line_is_a_failure_except_the_last_after_a_sigkill() -> None:
    rec = returned_record()
    rec["logs"]["ticks.jsonl"] = {"lines": 299, "lost": [299], "total": 300}
    assert any(f.startswith("log_lost: ticks.jsonl") for f in fc.judge(rec).failures)
    rec["app_sigkilled"] = True
    assert fc.judge(rec).failures == []
    rec["logs"]["events.jsonl"] = {"lines": 8, "lost": [3], "total": 9}
    assert any(f.startswith("log_lost: events.jsonl") for f in fc.judge(rec).failures)
    del rec["logs"]["events.jsonl"]
    assert any("missing" in f for f in fc.judge(rec).failures)


def sigterm_record(answered: bool) -> dict[str, Any]:
    """SIGTERM mid-descent: answered (RETURN, exit 3), or lost (the app landed, exit 0)."""
    rec = returned_record() if answered else landed_record()
    rec.update(kind="app_sigterm", injected=True, app_signals=["SIGTERM"])
    if answered:
        rec["app_reason"] = "stopped by signal"
        rec["app_actions"] = ["safe_state return (stopped by signal)", "result aborted_safe"]
    else:
        rec["app_reason"] = "touchdown on the deck confirmed"
        rec["app_actions"] = ["disarm(touchdown)", "result landed: touchdown"]
    return rec


def test_a_sigterm_the_app_never_answers_is_a_failure() -> None:
    assert fc.judge(sigterm_record(answered=True)).failures == []
    v = fc.judge(sigterm_record(answered=False))
    assert [f.split(":")[0] for f in v.failures] == ["signal_ignored"]
    # a double SIGTERM whose second signal ended the process after the handover: answered
    rec = sigterm_record(answered=True)
    rec.update(kind="app_double_sigterm", app_exit=-15, app_signals=["SIGTERM", "SIGTERM"])
    assert fc.judge(rec).failures == []
    # the same lost signal on a control flight is not judged (nothing was sent)
    rec = sigterm_record(answered=False)
    rec["kind"] = "none"
    assert fc.judge(rec).failures == []


def test_a_vehicle_left_armed_is_a_failure() -> None:
    rec = returned_record()
    rec["stub_final"].update(outcome="airborne", armed=True)
    v = fc.judge(rec)
    assert any(f.startswith("left_armed") for f in v.failures)
    assert v.final_state == "airborne armed"


def test_no_ground_truth_or_a_runner_error_is_never_safe() -> None:
    rec = returned_record()
    rec["stub_final"] = None
    assert any(f.startswith("no_ground_truth") for f in fc.judge(rec).failures)
    rec = returned_record()
    rec["runner_error"] = "StubError: not ready"
    assert fc.judge(rec).verdict == "failure"


def test_a_vehicle_the_pilot_brought_home_is_safe_but_needed_the_pilot() -> None:
    rec = returned_record()
    rec["pilot"] = {"mode_before": "AUTO_LOITER", "app_running": False}
    v = fc.judge(rec)
    assert v.failures == [] and v.verdict == "safe, needs the pilot"
    assert v.final_state == "hover AUTO_LOITER → pilot RTL → touchdown_pad"


def test_a_refused_flight_that_never_flew_is_safe() -> None:
    rec = landed_record()
    rec.update(app_exit=4, app_summary=None, stub_at_app_exit=None)
    rec["stub_final"].update(outcome="never_flew", final_touchdown=None, touchdowns=[], events=[])
    rec["not_injected"] = "the app exited (4) first"
    v = fc.judge(rec)
    assert v.failures == [] and v.final_state == "never_flew"
    assert v.notes == ["no fault injected: the app exited (4) first"]


@pytest.mark.parametrize("fired", [True, False])
def test_an_app_fault_that_never_fired_is_not_injected(tmp_path: Path, fired: bool) -> None:
    """``_collect`` reads ``fault_app.py``'s mark: without it an armed app fault was not a test
    of that fault, and the flight is counted not injected."""
    plan = fc.make_plan(5, 0, ["nan_model"])
    flight = fc.Flight(plan, tmp_path, fc.Registry())
    app_dir = tmp_path / "app"
    app_dir.mkdir()
    (app_dir / "output.txt").write_text("flightapp output\n")
    flight.app = fc.App(None, app_dir)  # type: ignore[arg-type]  # only its files are read
    flight.rec["injected"] = True
    if fired:
        (app_dir / fc.FAULT_MARK).write_text("nan_model\n")
    flight._collect()
    assert flight.rec["app_fault_fired"] is fired
    assert flight.rec["injected"] is fired
    assert ("not_injected" in flight.rec) is not fired
    judged = {**flight.rec, "verdict": "safe", "final_state": "touchdown_deck"}
    assert fc.summarise([judged])["totals"]["not_injected"] == int(not fired)


# -- what the app and the vehicle did -------------------------------------------------------------
def test_app_actions_and_vehicle_modes_after_the_fault() -> None:
    ticks = [
        {"t": 9.0, "action": "hold", "rule": "camera"},  # before the fault: left out
        {"t": 10.0, "action": "continue", "rule": "nominal"},
        {"t": 10.1, "action": "climb_search", "rule": "camera"},
        {"t": 10.2, "action": "climb_search", "rule": "camera"},
        {"t": 13.0, "action": "hold", "rule": "camera"},
        {"t": 15.0, "action": "return", "rule": "camera"},
    ]
    events = [{"t": 16.0, "kind": "result", "outcome": "aborted_safe", "reason": "camera: dead"}]
    assert fc.app_actions(ticks, events, 10.0) == [
        "climb_search(camera)",
        "hold(camera)",
        "return(camera)",
        "result aborted_safe: camera: dead",
    ]
    outcome = {
        "events": [
            {"t_s": 5.0, "kind": "mode", "mode": "OFFBOARD", "text": "Mode OFFBOARD (command)"},
            {"t_s": 21.0, "kind": "failsafe", "mode": "AUTO_LOITER", "text": "Failsafe: x"},
            {"t_s": 25.0, "kind": "mode", "mode": "AUTO_RTL", "text": "Mode AUTO_RTL (rc)"},
            {"t_s": 40.0, "kind": "disarmed", "mode": "AUTO_RTL", "text": "Disarmed (landed)"},
        ]
    }
    assert fc.vehicle_modes(outcome, 20.0) == [
        "failsafe→AUTO_LOITER",
        "AUTO_RTL [rc]",
        "disarmed",
    ]
    assert fc.compress(["a", "a", "b"]) == ["a", "b"]
    assert fc.compress([str(i) for i in range(20)], limit=5) == ["0", "1", "2", "3", "...", "19"]


def test_the_summary_counts_failures_by_kind() -> None:
    ok = {
        "kind": "none",
        "verdict": "safe",
        "final_state": "touchdown_deck (app landing)",
        "injected": True,
    }
    bad = {
        "injected": True,
        "kind": "link_loss",
        "verdict": "failure",
        "final_state": "ditched",
        "failures": ["ditched"],
    }
    pilot = {"kind": "app_sigkill", "verdict": "safe, needs the pilot", "final_state": "x"}
    stopped = {"kind": "none", "verdict": "stopped", "final_state": "airborne"}
    s = fc.summarise([ok, bad, pilot, stopped])
    assert s["totals"]["flights"] == 3 and s["totals"]["failures"] == 1
    assert s["totals"]["ditched"] == 1 and s["totals"]["needed_pilot"] == 1
    assert s["by_kind"]["none"]["flights"] == 1
    assert s["by_kind"]["link_loss"]["states"] == {"ditched": 1}
    text = fc.table(s)
    assert "| link_loss | 1 | 1 | 0 | 0 | ditched ×1 |" in text
    assert s["totals"]["not_injected"] == 1  # the pilot record has no "injected"
    assert "| app_sigkill | 1 | 0 | 1 | 1 | x ×1 |" in text


# -- the frozen camera ----------------------------------------------------------------------------
@pytest.fixture
def mjpeg_server() -> Iterator[tuple[int, list[int]]]:
    """A stand-in for the stub's /stream: parts ``frame-N`` with X-Frame-Seq N, every 20 ms."""
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    sent: list[int] = []
    stop = threading.Event()

    def serve() -> None:
        conn, _ = srv.accept()
        conn.recv(4096)
        conn.sendall(
            b"HTTP/1.0 200 OK\r\nContent-Type: multipart/x-mixed-replace; boundary=frame\r\n\r\n"
        )
        n = 0
        with conn:
            while not stop.is_set():
                body = b"frame-%d" % n
                head = b"--frame\r\nContent-Type: image/jpeg\r\nContent-Length: %d\r\n" % len(body)
                head += b"X-Frame-Seq: %d\r\nX-Capture-Monotonic-S: %.3f\r\n\r\n" % (
                    n,
                    time.monotonic(),
                )
                try:
                    conn.sendall(head + body + b"\r\n")
                except OSError:
                    return
                sent.append(n)
                n += 1
                time.sleep(0.02)

    t = threading.Thread(target=serve, daemon=True)
    t.start()
    yield int(srv.getsockname()[1]), sent
    stop.set()
    srv.close()
    t.join(timeout=2)


def _read_parts(f: Any, n: int) -> list[tuple[dict[str, str], bytes]]:
    parts: list[tuple[dict[str, str], bytes]] = []
    while len(parts) < n:
        lines = fc._read_block(f)
        headers = {}
        for line in lines:
            k, _, v = line.decode().partition(":")
            headers[k.strip().lower()] = v.strip()
        if "content-length" not in headers:
            continue
        body = f.read(int(headers["content-length"]))
        parts.append((headers, body))
    return parts


def test_the_relay_passes_frames_and_a_freeze_repeats_the_image_with_new_stamps(
    mjpeg_server: tuple[int, list[int]],
) -> None:
    port, _ = mjpeg_server
    relay = fc.FreezeRelay(f"http://127.0.0.1:{port}/stream")
    try:
        with socket.create_connection(("127.0.0.1", relay.port), timeout=5) as s:
            s.sendall(b"GET /stream HTTP/1.0\r\n\r\n")
            f = s.makefile("rb")
            head = fc._read_block(f)
            assert head[0].startswith(b"HTTP/1.0 200")
            before = _read_parts(f, 3)
            assert [b for _, b in before] == [
                b"frame-%s" % h["x-frame-seq"].encode() for h, _ in before
            ]
            relay.freeze(0.3)
            frozen = _read_parts(f, 5)
            seqs = [int(h["x-frame-seq"]) for h, _ in frozen]
            assert seqs == sorted(seqs) and len(set(seqs)) == 5, "new sequence numbers"
            images = {b for _, b in frozen[1:]}  # the first may have been relayed before
            assert len(images) == 1, "one image, again and again"
            stuck = int(images.pop().removeprefix(b"frame-"))
            assert stuck < seqs[1], "an image from before the freeze"
            assert all(int(h["content-length"]) == len(b) for h, b in frozen)
            time.sleep(0.35)
            # what the relay sent while frozen may still be in the socket: skip it
            after = _read_parts(f, 40)
            live = [(h, b) for h, b in after if b != b"frame-%d" % stuck]
            assert len(live) >= 3
            assert [b for _, b in live] == [
                b"frame-%s" % h["x-frame-seq"].encode() for h, _ in live
            ]
        assert relay.frozen_parts >= 5
    finally:
        relay.close()


# -- one real campaign ----------------------------------------------------------------------------
@pytest.mark.flight
@pytest.mark.slow
@pytest.mark.timeout(300)
def test_a_small_campaign_control_and_camera_blackout_ends_safe(tmp_path: Path) -> None:
    """Two real flights at once (the app against the stub with its camera): a control flight and
    a camera blackout mid-descent. Both end safe on the stub's ground truth, disarmed, every
    process ended, and the results file holds both records."""
    plans = fc.make_plans(6, 2, kinds=["none", "camera_blackout"])
    assert {p.kind for p in plans} == {"none", "camera_blackout"}
    # seed 6: a 4.3 s blackout at 3 m, longer than the app's 2 s camera timeout
    assert next(p for p in plans if p.kind == "camera_blackout").params["duration_s"] > 2.5
    out = tmp_path / "campaign.json"
    registry = fc.Registry()
    doc = fc.run_campaign(plans, 2, out, tmp_path / "flights", {"seed": 6}, False, registry)
    saved = json.loads(out.read_text())
    assert saved["finished"] is True and len(saved["flights"]) == 2
    for rec in doc["flights"]:
        detail = json.dumps({k: rec.get(k) for k in ("failures", "app_actions", "vehicle_modes")})
        assert rec["verdict"] != "failure", f"{rec['kind']}: {detail}"
        assert rec["injected"], rec.get("not_injected")
        assert rec["stub_final"]["outcome"] in fc.SAFE_RESTS
        assert rec["stub_final"]["armed"] is False
        assert rec["app_exit"] in (0, 3), detail
        print(f"{rec['kind']}: {rec['final_state']}, exit {rec['app_exit']}, {rec['wall_s']} s")
    blackout = next(r for r in doc["flights"] if r["kind"] == "camera_blackout")
    assert any("(camera)" in a for a in blackout["app_actions"]), blackout["app_actions"]
    assert doc["summary"]["totals"]["failures"] == 0
    assert not registry._procs, "every process was ended and forgotten"
