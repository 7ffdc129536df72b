"""What the operator sees: the STATUSTEXT chosen for each event, its text limit, the rate limit
(with a property test over arbitrary event sequences), the terminal line, the sending task, the
stub's record of what it received, and a mission flown in-process with the operator attached.
"""

from __future__ import annotations

import asyncio
import io
import logging
import math
from pathlib import Path
from typing import Any

import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink2

from flightapp.errors import PreflightError
from flightapp.operator import (
    MAX_PENDING,
    MAX_PER_WINDOW,
    MAX_TEXT_CHARS,
    WINDOW_S,
    Severity,
    StatusMessage,
    StatusSample,
    StatusTextLimiter,
    fit_text,
    format_status_line,
    format_wait_line,
    status_message,
)
from flightapp.operator_link import Operator, StatusTextLink, TerminalStatus, WaitLine
from flightapp.safety.types import Rule, SafetyAction, SafetyDecision, VelocitySetpoint
from sitl_stub import statustext

S = Severity


# -- texts ---------------------------------------------------------------------------------------
def test_a_short_text_is_kept_as_it_is() -> None:
    assert fit_text("Boat in view: descending") == "Boat in view: descending"


def test_a_long_text_is_cut_at_a_word_and_marked() -> None:
    text = fit_text("Handover RETURN: link lost: no heartbeat for 2.5 s while descending at 3 m")
    assert len(text) <= MAX_TEXT_CHARS
    assert text.endswith("..")
    assert text.startswith("Handover RETURN: link lost: no heartbeat for")
    assert not text[:-2].endswith(" "), "cut at a word, not in one"


def test_a_text_without_spaces_is_cut_hard() -> None:
    text = fit_text("x" * 200)
    assert text == "x" * (MAX_TEXT_CHARS - 2) + ".."


def test_non_ascii_is_made_ascii_so_one_character_is_one_byte() -> None:
    text = fit_text("HOLD → RETURN at 30°, Zürich\tboat")
    assert text == "HOLD -> RETURN at 30 deg, Zurich boat"
    assert text.encode("ascii")


@given(st.text(max_size=300))
def test_no_text_ever_exceeds_the_field(text: str) -> None:
    out = fit_text(text)
    assert len(out.encode("ascii")) <= MAX_TEXT_CHARS < 50


# -- which events are told, how ------------------------------------------------------------------
def test_the_descent_phase_is_info_and_superseded_by_the_next_phase() -> None:
    msg = status_message("phase", {"frm": "acquire", "to": "track", "reason": "boat in view"})
    assert msg == StatusMessage(S.INFO, "Boat in view: descending", "phase")


def test_phases_told_by_another_event_are_not_sent_twice() -> None:
    assert status_message("phase", {"to": "aborted", "reason": "x"}) is None
    assert status_message("phase", {"to": "disarmed", "reason": "x"}) is None


def test_a_handover_is_a_warning_naming_the_action_and_the_reason() -> None:
    msg = status_message("handover", {"action": "return", "reason": "lost target for 5.0 s"})
    assert msg is not None
    assert (msg.severity, msg.text) == (S.WARNING, "Handover RETURN: lost target for 5.0 s")
    assert msg.key is None, "a handover is never coalesced away"


def test_the_preflight_warnings_fit_without_a_cut() -> None:
    for text in (
        "NAV_DLL_ACT = 0: the autopilot does nothing on data-link loss",
        "FS_GCS_ENABLE = 0: no failsafe on ground-station link loss",
    ):
        msg = status_message("warning", {"text": text})
        assert msg is not None and msg.severity == S.WARNING
        assert not msg.text.endswith(".."), msg.text


def test_a_refusal_is_critical_and_its_long_reason_is_shortened() -> None:
    reason = (
        "unsafe failsafe parameters: COM_OBL_RC_ACT = 0 (Position mode): if the app stops, "
        "the vehicle would come down over the water"
    )
    msg = status_message("result", {"outcome": "refused", "reason": reason})
    assert msg is not None and msg.severity == S.CRITICAL
    assert msg.text.startswith("Refused: failsafe COM_OBL_RC_ACT=0")
    assert len(msg.text) <= MAX_TEXT_CHARS


def test_the_results_severities() -> None:
    landed = status_message("result", {"outcome": "landed", "reason": "on the deck: disarm"})
    aborted = status_message("result", {"outcome": "aborted_safe", "reason": "stopped by signal"})
    error = status_message("result", {"outcome": "error", "reason": "boom"})
    assert landed == StatusMessage(S.NOTICE, "Landed on the deck", "result")
    assert aborted == StatusMessage(S.WARNING, "Aborted safely: stopped by signal", "result")
    assert error is not None and error.severity == S.CRITICAL


def test_a_handover_the_autopilot_refused_is_critical() -> None:
    msg = status_message("handover_refused", {"action": "land", "error": "land: DENIED"})
    assert msg == StatusMessage(S.CRITICAL, "LAND refused: land: DENIED")


def test_only_a_new_landing_attempt_is_news() -> None:
    assert status_message("attempt", {"number": 1}) is None
    assert status_message("attempt", {"number": 2}) == StatusMessage(
        S.NOTICE, "Landing attempt 2", "attempt"
    )


def test_bookkeeping_events_are_not_sent() -> None:
    for kind in ("failsafe_params", "leave_offboard", "tick", "something_new"):
        assert status_message(kind, {"a": 1}) is None
    assert status_message("warning", {"text": "   "}) is None


# -- the rate limit ------------------------------------------------------------------------------
def info(text: str, key: str | None = None) -> StatusMessage:
    return StatusMessage.of(S.INFO, text, key)


def test_two_go_at_once_and_the_third_waits_for_the_window() -> None:
    lim = StatusTextLimiter()
    for text in ("a", "b", "c"):
        lim.submit(info(text))
    first, second = lim.release(0.0), lim.release(0.0)
    assert first is not None and second is not None
    assert (first.text, second.text) == ("a", "b")
    assert lim.release(0.5) is None
    assert lim.release(WINDOW_S - 0.01) is None
    msg = lim.release(WINDOW_S)
    assert msg is not None and msg.text == "c"


def test_a_newer_phase_replaces_the_one_still_waiting() -> None:
    lim = StatusTextLimiter()
    lim.sent_t = [0.0, 0.0]  # no slot until WINDOW_S
    lim.submit(info("Arming", "phase"))
    lim.submit(info("Taking off", "phase"))
    assert [m.text for m in lim.pending] == ["Taking off"]
    assert lim.dropped == 1


def test_a_phase_never_replaces_a_more_important_message_with_its_key() -> None:
    lim = StatusTextLimiter()
    lim.submit(StatusMessage.of(S.CRITICAL, "Refused: x", "result"))
    lim.submit(info("Preflight check passed", "result"))
    assert [m.text for m in lim.pending] == ["Refused: x", "Preflight check passed"]


def test_the_most_important_goes_first_and_equals_keep_their_order() -> None:
    lim = StatusTextLimiter()
    lim.submit(info("first info"))
    lim.submit(StatusMessage.of(S.WARNING, "Handover HOLD: x"))
    lim.submit(info("second info"))
    texts = []
    t = 0.0
    while lim.pending:
        m = lim.release(t)
        if m is not None:
            texts.append(m.text)
        t += 0.1
    assert texts == ["Handover HOLD: x", "first info", "second info"]


def test_a_flood_drops_the_least_important_never_the_critical() -> None:
    lim = StatusTextLimiter()
    lim.sent_t = [0.0, 0.0]
    lim.submit(StatusMessage.of(S.CRITICAL, "Refused: y"))
    for i in range(3 * MAX_PENDING):
        lim.submit(info(f"warning {i}"))
    assert len(lim.pending) == MAX_PENDING
    assert lim.pending[0].text == "Refused: y"
    assert lim.pending[-1].text == f"warning {3 * MAX_PENDING - 1}", "the newest info is kept"
    assert lim.release(WINDOW_S) == StatusMessage(S.CRITICAL, "Refused: y")


events = st.lists(
    st.tuples(
        st.one_of(st.just(0.0), st.floats(min_value=0.0, max_value=1.5)),  # bursts and gaps
        st.one_of(
            st.none(),  # only a poll
            st.tuples(
                st.sampled_from(list(Severity)),
                st.text(max_size=80),
                st.sampled_from([None, "phase", "result", "fault"]),
            ),
        ),
    ),
    max_size=80,
)


FLOOD = [(0.0, (S.INFO, f"m{i}", None)) for i in range(2)] + [(0.0, (S.CRITICAL, "stop", None))]
FLOOD += [(0.0, (S.INFO, f"n{i}", None)) for i in range(MAX_PENDING + 1)]
"""Two sent, then a critical message buried under more than fit in the queue."""


@settings(max_examples=300, deadline=None)
@example(FLOOD)
@given(events)
def test_no_sequence_of_events_breaks_the_limits_or_loses_the_most_important(
    steps: list[tuple[float, tuple[Severity, str, str | None] | None]],
) -> None:
    lim = StatusTextLimiter()
    sent: list[tuple[float, StatusMessage]] = []
    submitted: list[StatusMessage] = []
    t = 0.0

    def poll() -> None:
        while (m := lim.release(t)) is not None:
            sent.append((t, m))

    for dt, what in steps:
        t += dt
        if what is not None:
            msg = StatusMessage.of(*what)
            submitted.append(msg)
            lim.submit(msg)
        poll()
    while lim.pending:  # afterwards, poll until everything waiting has gone
        t += 0.05
        poll()
    times = [ts for ts, _ in sent]
    for i in range(len(times) - MAX_PER_WINDOW):
        span = times[i + MAX_PER_WINDOW] - times[i]
        assert span > 1.0 and span >= WINDOW_S - 1e-9, "≤ 2 per rolling second"
    assert all(len(m.text.encode("ascii")) <= 50 for _, m in sent)
    assert len(sent) + lim.dropped == len(submitted)
    if submitted:
        top = min(m.severity for m in submitted)
        newest_top = [m for m in submitted if m.severity == top][-1]
        assert any(m is newest_top for _, m in sent), "the most important message was dropped"


# -- the terminal line ---------------------------------------------------------------------------
def test_the_status_line_shows_phase_height_offset_estimate_and_action() -> None:
    line = format_status_line(StatusSample("track", 4.23, (12.0, -30.4), (0.8, -0.3), "continue"))
    assert line.startswith("TRACK")
    assert "h   4.2 m" in line
    assert "boat  +12  -30 px" in line
    assert "deck  +0.8 N  -0.3 E m" in line
    assert line.endswith("continue")


def test_unknown_values_show_as_unknown_not_nan() -> None:
    line = format_status_line(StatusSample("acquire", math.nan, None, (math.inf, 0.0), "continue"))
    assert "nan" not in line.lower() and "inf" not in line.lower()
    assert "boat not seen" in line and "deck -" in line and "h     - m" in line


def test_the_status_line_fits_the_width() -> None:
    sample = StatusSample("touchdown", 0.1, (1.0, 2.0), (0.1, 0.2), "climb_search")
    assert len(format_status_line(sample, width=30)) == 30


class Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_not_a_tty_writes_nothing() -> None:
    out = io.StringIO()
    t = TerminalStatus(out)
    assert not t.due(0.0)
    t.show("TRACK h 3 m", 0.0)
    t.close()
    assert out.getvalue() == ""


def test_on_a_tty_the_line_is_redrawn_in_place_at_most_4_times_a_second() -> None:
    out = Tty()
    t = TerminalStatus(out)
    try:
        shown = 0
        for i in range(40):  # 2 s at 20 Hz
            now = i * 0.05
            if t.due(now):
                t.show(f"line {i}", now)
                shown += 1
        assert shown == 8
        assert "\n" not in out.getvalue()
        assert out.getvalue().startswith("\rline 0\x1b[K\rline 5\x1b[K")
    finally:
        t.close()
    assert out.getvalue().endswith("\n"), "the last line is kept, the prompt below it"


def test_a_log_record_clears_the_line_first_and_the_filter_goes_at_close() -> None:
    handler = logging.StreamHandler(io.StringIO())
    root = logging.getLogger()
    root.addHandler(handler)
    try:
        out = Tty()
        t = TerminalStatus(out)
        t.show("TRACK", 0.0)
        logging.getLogger("flightapp.test").warning("something")
        assert out.getvalue() == "\rTRACK\x1b[K\r\x1b[K"
        assert t.due(0.01), "redrawn at the next tick, below the log line"
        t.close()
        assert not handler.filters
    finally:
        root.removeHandler(handler)


# -- sending -------------------------------------------------------------------------------------
class Recorder:
    def __init__(self, fail: bool = False) -> None:
        self.sent: list[tuple[float, Severity, str]] = []
        self.fail = fail
        self.calls = 0

    async def __call__(self, severity: Severity, text: str) -> None:
        self.calls += 1
        if self.fail:
            raise RuntimeError("no system")
        self.sent.append((asyncio.get_running_loop().time(), severity, text))


async def test_the_link_sends_two_at_once_and_the_rest_when_allowed() -> None:
    send = Recorder()
    async with StatusTextLink(send) as link:
        for i in range(3):
            link.post(info(f"m{i}"))
        await asyncio.sleep(0.2)
        assert [s[2] for s in send.sent] == ["m0", "m1"]
    # the exit waited for the third (the flight's result must reach the operator)
    assert [s[2] for s in send.sent] == ["m0", "m1", "m2"]
    assert send.sent[2][0] - send.sent[0][0] >= WINDOW_S - 0.01


async def test_a_failing_send_is_logged_once_and_never_raises(
    caplog: pytest.LogCaptureFixture,
) -> None:
    send = Recorder(fail=True)
    with caplog.at_level(logging.WARNING, logger="flightapp.operator"):
        async with StatusTextLink(send) as link:
            for i in range(3):
                link.post(StatusMessage.of(S.CRITICAL, f"m{i}"))
    assert send.calls == 3 and link.failed == 3
    assert len([r for r in caplog.records if "STATUSTEXT" in r.getMessage()]) == 1


async def test_a_cancelled_flight_does_not_wait_for_the_queue() -> None:
    send = Recorder()
    loop = asyncio.get_running_loop()
    link = StatusTextLink(send)
    await link.__aenter__()
    for i in range(5):
        link.post(info(f"m{i}"))
    await asyncio.sleep(0.05)
    t0 = loop.time()
    await link.__aexit__(asyncio.CancelledError, asyncio.CancelledError(), None)
    assert loop.time() - t0 < 0.5
    assert len(send.sent) == 2


async def test_a_refusal_raised_through_the_operator_still_goes_out() -> None:
    """``flightapp check``: the refusal is posted and the PreflightError leaves the ``async
    with``; the message is sent before the vehicle closes."""
    send = Recorder()
    with pytest.raises(PreflightError):
        async with Operator(send, None) as op:
            op.event("phase", {"to": "arm"})
            op.event("phase", {"to": "takeoff"})
            op.event("result", {"outcome": "refused", "reason": "the vehicle is already armed"})
            raise PreflightError("the vehicle is already armed")
    assert [x[1:] for x in send.sent] == [
        (S.CRITICAL, "Refused: the vehicle is already armed"),  # the most important first
        (S.INFO, "Taking off"),  # "Arming" was superseded before it went
    ]


# -- a long wait's bar -----------------------------------------------------------------------------
def test_the_wait_line_fills_its_bar_toward_the_time_limit() -> None:
    start = format_wait_line("vehicle health", 0.0, 60.0, "position, home")
    assert start == "waiting for vehicle health [--------------------]   0 / 60 s  position, home"
    half = format_wait_line("vehicle health", 30.0, 60.0)
    assert "[##########----------]  30 / 60 s" in half
    late = format_wait_line("vehicle health", 75.0, 60.0)  # past the limit: full, not beyond
    assert "[####################]  60 / 60 s" in late
    assert len(format_wait_line("x" * 300, 1.0, 2.0, width=40)) == 40


async def test_a_long_wait_draws_its_bar_on_a_tty_and_clears_it_at_the_end() -> None:
    out = Tty()
    terminal = TerminalStatus(out, period_s=0.01)
    try:
        details = iter(["armable, position", "position"])
        async with WaitLine(terminal, "vehicle health", 60.0, lambda: next(details, "")):
            await asyncio.sleep(0.1)  # one await inside the block, as a library's wait
    finally:
        terminal.close()
    drawn = out.getvalue()
    assert drawn.count("\rwaiting for vehicle health [") >= 3, drawn
    assert "armable, position" in drawn and "\n" not in drawn
    assert drawn.endswith("\r\x1b[K"), "the line is cleared when the wait ends"


async def test_a_wait_shows_nothing_where_the_stream_is_not_a_tty() -> None:
    out = io.StringIO()
    async with Operator(None, out, live_line=False) as op, op.waiting("the autopilot", 30.0):
        await asyncio.sleep(0.05)
    assert out.getvalue() == ""


async def test_check_shows_its_waits_but_not_the_flights_live_line() -> None:
    out = Tty()
    snap: Any = type("Snap", (), {"height_m": 5.0})()
    async with Operator(None, out, live_line=False) as op:
        op.tick(0.0, "track", snap, None, decision(SafetyAction.CONTINUE), None)
        assert out.getvalue() == ""
        async with op.waiting("vehicle health", 60.0):
            await asyncio.sleep(0.05)
    assert "waiting for vehicle health" in out.getvalue()


async def test_a_failing_detail_leaves_the_wait_line_without_it() -> None:
    out = Tty()
    terminal = TerminalStatus(out, period_s=0.01)

    def broken() -> str:
        raise RuntimeError("no cache yet")

    try:
        async with WaitLine(terminal, "a camera frame", 9.0, broken):
            await asyncio.sleep(0.03)
    finally:
        terminal.close()
    assert "waiting for a camera frame [" in out.getvalue()


def decision(action: SafetyAction, reason: str = "r") -> SafetyDecision:
    sp = VelocitySetpoint(0.0, 0.0, -0.5, 0.0) if action == SafetyAction.CLIMB_SEARCH else None
    return SafetyDecision(action, sp, reason, Rule.CAMERA)


async def test_the_operator_tells_a_climb_to_search_once_per_climb() -> None:
    send = Recorder()
    snap: Any = type("Snap", (), {"height_m": 5.0})()
    async with Operator(send, None) as op:
        for action in ("continue", "climb_search", "climb_search", "continue", "climb_search"):
            op.tick(0.0, "track", snap, None, decision(SafetyAction(action), "lost"), None)
            await asyncio.sleep(0.01)  # each tick is a control period apart
    texts = [s[2] for s in send.sent]
    assert texts == ["Climbing to search: lost", "Climbing to search: lost"]


# -- the stub's record ---------------------------------------------------------------------------
def parsed(text: bytes, severity: int = 4, chunk: tuple[int, int] = (0, 0)) -> Any:
    sender = mavlink2.MAVLink(None, srcSystem=1, srcComponent=195)
    frame = mavlink2.MAVLink_statustext_message(severity, text, *chunk).pack(sender)
    (msg,) = mavlink2.MAVLink(None).parse_buffer(frame)
    return msg


def test_the_stub_records_each_statustext_with_its_length_and_sender() -> None:
    records: list[tuple[str, dict[str, Any]]] = []
    on_statustext = statustext.recorder(lambda kind, fields: records.append((kind, fields)))
    on_statustext(parsed(b"Handover RETURN: lost target"))
    on_statustext(parsed(b"x" * 50, severity=6, chunk=(3, 0)))
    (k1, r1), (k2, r2) = records
    assert k1 == k2 == "statustext_received"
    assert r1 == {
        "text": "Handover RETURN: lost target",
        "length": 28,
        "severity": "WARNING",
        "sysid": 1,
        "compid": 195,
        "id": 0,
        "chunk_seq": 0,
    }
    assert (r2["length"], r2["severity"], r2["id"]) == (50, "INFO", 3)


def test_the_stub_vehicle_hands_statustext_to_the_recorder(tmp_path: Path) -> None:
    """Through ``MavlinkVehicle``'s dispatch, as a datagram on its UDP port."""
    import select
    import socket

    from sitl_stub.autopilot import Autopilot
    from sitl_stub.link import UdpLink, parse_endpoint
    from sitl_stub.mavlink_vehicle import MavlinkVehicle
    from sitl_stub.params import ParamTable
    from sitl_stub.scenario import Scenario, build_world

    world = build_world(Scenario())
    ap = Autopilot(world, ParamTable(), warmup_s=0.5)
    link = UdpLink(parse_endpoint("udpin:127.0.0.1:0"))
    records: list[tuple[str, dict[str, Any]]] = []
    vehicle = MavlinkVehicle(link, ap, ap.params, 42, record=lambda k, f: records.append((k, f)))
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        app = mavlink2.MAVLink(None, srcSystem=42, srcComponent=195)
        frame = mavlink2.MAVLink_statustext_message(6, b"Touchdown", 0, 0).pack(app)
        sock.sendto(frame, ("127.0.0.1", link.local_port))
        select.select([link], [], [], 1.0)
        vehicle.poll(ap.t_s)
    finally:
        sock.close()
        link.close()
    texts = [(k, f["text"], f["severity"]) for k, f in records]
    assert texts == [("statustext_received", "Touchdown", "INFO")]


class _BrokenTty(Tty):
    def write(self, s: str) -> int:
        raise OSError("terminal hung up")


async def test_a_broken_terminal_never_replaces_what_the_wait_raised() -> None:
    terminal = TerminalStatus(_BrokenTty(), period_s=0.01)
    try:
        with pytest.raises(PreflightError, match="not ready"):
            async with WaitLine(terminal, "vehicle health", 60.0):
                await asyncio.sleep(0.05)
                raise PreflightError("vehicle health: not ready")
        async with WaitLine(terminal, "vehicle health", 60.0):  # and a wait that succeeds
            await asyncio.sleep(0.05)
    finally:
        terminal.close()  # on a broken stream too: quietly


async def test_a_cancelled_wait_stays_cancelled() -> None:
    """A SIGINT during a long wait cancels the mission's task: the line must not swallow it."""
    out = Tty()
    terminal = TerminalStatus(out, period_s=0.01)

    async def waiting() -> None:
        async with WaitLine(terminal, "the autopilot", 30.0):
            await asyncio.sleep(10.0)

    try:
        task = asyncio.create_task(waiting())
        await asyncio.sleep(0.05)
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task
    finally:
        terminal.close()
    assert out.getvalue().endswith("\r\x1b[K")
