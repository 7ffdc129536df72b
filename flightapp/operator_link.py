"""What the operator sees, the I/O part: STATUSTEXT sent from a task of its own, and the status
line in a terminal. The choices (which event, which text, when) are ``flightapp.operator``.

- ``StatusTextLink`` sends what the limiter releases; ``post`` never blocks, and a failed send
  is logged once and ignored: the operator's view must never block or break the flight.
- ``TerminalStatus`` redraws the line in place, only when the stream is a TTY (logs and CI stay
  clean); ``WaitLine`` draws a long wait's bar on it from a task of its own.
- ``Operator`` is the mission's one handle on both (``async with``).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import shutil
import time
from collections.abc import Awaitable, Callable, Mapping
from typing import TYPE_CHECKING, Any, TextIO

from flightapp.operator import (
    Severity,
    StatusMessage,
    StatusSample,
    StatusTextLimiter,
    deck_offset_ne_m,
    format_status_line,
    format_wait_line,
    status_message,
)

if TYPE_CHECKING:
    from flightapp.policy.track import TargetTracker
    from flightapp.safety.types import SafetyDecision, VehicleSnapshot
    from flightapp.vision.detection import Detection

log = logging.getLogger("flightapp.operator")

STATUS_PERIOD_S = 0.25
"""The terminal line is redrawn at most 4 times a second."""
SEND_TIMEOUT_S = 1.0
"""A send that takes longer counts as failed (MAVSDK's took < 2 ms, docs/FACTS.md §1)."""
FLUSH_S = 0.3
"""After the last send, before MAVSDK and the link guard may be closed (without it the result
of a SIGINT flight, sent 1 ms before the close, was lost in 2 of 9 flights against the stub)."""
DRAIN_S = 3.5
"""At the end, how long the messages still waiting (the result) may take to go out: behind the
window's sends and the safe state's messages it can wait up to three windows of 1.1 s."""


class TerminalStatus:
    """The status line, redrawn in place on a TTY at most every ``period_s``; on anything else
    (a log file, CI) it writes nothing. A log record clears the line first (the root logger's
    handlers get a filter for that while the line is in use), so log lines are not garbled."""

    def __init__(self, stream: TextIO, period_s: float = STATUS_PERIOD_S) -> None:
        self.stream, self.period_s = stream, period_s
        isatty = getattr(stream, "isatty", None)
        self.enabled = bool(isatty and isatty())
        self._last_t = -math.inf
        self._shown = False
        self._filter = _ClearBeforeLog(self)
        if self.enabled:
            for h in logging.getLogger().handlers:
                h.addFilter(self._filter)

    def due(self, now: float) -> bool:
        return self.enabled and now - self._last_t >= self.period_s

    def show(self, line: str, now: float) -> None:
        if not self.enabled:
            return
        self._last_t = now
        width = shutil.get_terminal_size((100, 24)).columns - 1
        self.stream.write("\r" + line[:width] + "\x1b[K")
        self.stream.flush()
        self._shown = True

    def clear(self) -> None:
        if self._shown:
            self._shown, self._last_t = False, -math.inf
            with contextlib.suppress(OSError, ValueError):  # a terminal that went away
                self.stream.write("\r\x1b[K")
                self.stream.flush()

    def close(self) -> None:
        if self._shown:
            self._shown = False
            with contextlib.suppress(OSError, ValueError):
                self.stream.write("\n")
                self.stream.flush()
        for h in logging.getLogger().handlers:
            h.removeFilter(self._filter)


class _ClearBeforeLog(logging.Filter):
    def __init__(self, status: TerminalStatus) -> None:
        super().__init__()
        self.status = status

    def filter(self, record: logging.LogRecord) -> bool:
        with contextlib.suppress(Exception):
            self.status.clear()
        return True


class WaitLine:
    """``async with``: while the block waits (one await inside a library is enough: the
    connection), the wait's line with its bar toward ``timeout_s`` (``format_wait_line``),
    redrawn every ``STATUS_PERIOD_S`` by a task of its own and cleared at the end. Nothing on a
    terminal that is not a TTY, or without one. ``detail()`` says what the wait is still
    waiting for; if it raises, the line goes without it."""

    def __init__(
        self,
        terminal: TerminalStatus | None,
        what: str,
        timeout_s: float,
        detail: Callable[[], str] | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.terminal, self.what, self.timeout_s = terminal, what, timeout_s
        self.detail, self._clock = detail, clock
        self._task: asyncio.Task[None] | None = None
        self._t0 = 0.0

    async def __aenter__(self) -> WaitLine:
        if self.terminal is not None and self.terminal.enabled:
            self._t0 = self._clock()
            self._task = asyncio.create_task(self._draw())
        return self

    async def __aexit__(self, *exc: Any) -> None:
        """Stop the drawing; whatever the block raised goes on unchanged (a failed terminal
        never replaces it, and a cancellation of the caller is not swallowed here)."""
        task, self._task = self._task, None
        if task is None:
            return
        task.cancel()
        await asyncio.wait({task})
        if not task.cancelled() and task.exception() is not None:
            log.warning("the wait's terminal line failed: %s", task.exception())
        if self.terminal is not None:
            with contextlib.suppress(Exception):
                self.terminal.clear()

    def line(self) -> str:
        detail = ""
        if self.detail is not None:
            try:
                detail = self.detail()
            except Exception:  # the operator's view must never break the wait
                detail = ""
        width = shutil.get_terminal_size((100, 24)).columns - 1
        return format_wait_line(self.what, self._clock() - self._t0, self.timeout_s, detail, width)

    async def _draw(self) -> None:
        assert self.terminal is not None
        while True:
            try:
                self.terminal.show(self.line(), self._clock())
            except Exception as e:  # a terminal that went away: stop drawing, the wait goes on
                log.warning("the wait's terminal line stopped: %s", e)
                return
            await asyncio.sleep(self.terminal.period_s)


# -- sending ---------------------------------------------------------------------------------------
Sender = Callable[[Severity, str], Awaitable[None]]


class StatusTextLink:
    """Sends what the limiter releases, from its own task: ``post`` never blocks. A failed send
    is logged once (then only counted) and the message is not retried."""

    def __init__(self, send: Sender, clock: Callable[[], float] = time.monotonic) -> None:
        self._send, self._clock = send, clock
        self.limiter = StatusTextLimiter()
        self._wake = asyncio.Event()
        self._task: asyncio.Task[None] | None = None
        self.sent = 0
        self.failed = 0
        self._last_send_t = -math.inf
        self._idle = asyncio.Event()
        """Set while nothing waits and nothing is being sent."""
        self._idle.set()

    def post(self, msg: StatusMessage) -> None:
        self.limiter.submit(msg)
        self._idle.clear()
        self._wake.set()

    async def __aenter__(self) -> StatusTextLink:
        self._task = asyncio.create_task(self._run(), name="statustext")
        return self

    async def __aexit__(self, exc_type: object, *rest: object) -> None:
        """Give the messages still waiting (the flight's result, a refusal) up to ``DRAIN_S``,
        unless the exit is a cancellation or an interrupt; then end the task."""
        if exc_type is None or (isinstance(exc_type, type) and issubclass(exc_type, Exception)):
            with contextlib.suppress(TimeoutError):
                async with asyncio.timeout(DRAIN_S):
                    await self._idle.wait()
            # the last frame must leave MAVSDK and the link guard before they are closed
            await asyncio.sleep(max(0.0, self._last_send_t + FLUSH_S - self._clock()))
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task

    async def _run(self) -> None:
        lim = self.limiter
        while True:
            if not lim.pending:
                self._idle.set()
            wait = lim.next_slot_t() - self._clock() if lim.pending else None
            if wait is None or wait > 0:
                self._wake.clear()
                with contextlib.suppress(TimeoutError):
                    async with asyncio.timeout(wait):
                        await self._wake.wait()
                continue
            msg = lim.release(self._clock())
            if msg is not None:
                await self._deliver(msg)

    async def _deliver(self, msg: StatusMessage) -> None:
        try:
            async with asyncio.timeout(SEND_TIMEOUT_S):
                await self._send(msg.severity, msg.text)
            self.sent += 1
            self._last_send_t = self._clock()
            log.debug("STATUSTEXT %s %r", msg.severity.name, msg.text)
        except Exception as e:  # the operator's view must never break the flight
            self.failed += 1
            if self.failed == 1:
                log.warning("cannot send STATUSTEXT (further failures not logged): %s", e)


class Operator:
    """The mission's handle: ``event`` turns flight-log events into STATUSTEXT, ``tick`` keeps
    the terminal line (``live_line``: ``land``, not ``check``) and reports the supervisor's
    climb to search, ``waiting`` shows a long wait's bar on the same terminal. Use
    ``async with``."""

    def __init__(
        self, send: Sender | None, stream: TextIO | None, *, live_line: bool = True
    ) -> None:
        self.link = StatusTextLink(send) if send is not None else None
        self.terminal = TerminalStatus(stream) if stream is not None else None
        self.live_line = live_line
        self._action = ""

    async def __aenter__(self) -> Operator:
        if self.link is not None:
            await self.link.__aenter__()
        return self

    async def __aexit__(self, *exc: Any) -> None:
        try:
            if self.link is not None:
                await self.link.__aexit__(*exc)
        finally:
            if self.terminal is not None:
                self.terminal.close()

    def event(self, kind: str, fields: Mapping[str, Any]) -> None:
        msg = status_message(kind, fields)
        if msg is not None and self.link is not None:
            self.link.post(msg)

    def tick(
        self,
        now: float,
        phase: str,
        snap: VehicleSnapshot,
        detection: Detection | None,
        decision: SafetyDecision,
        tracker: TargetTracker | None,
    ) -> None:
        action = decision.action.value
        if action != self._action and action == "climb_search" and self.link is not None:
            text = f"Climbing to search: {decision.reason}"
            self.link.post(StatusMessage.of(Severity.NOTICE, text, "action"))
        self._action = action
        t = self.terminal
        if t is None or not self.live_line or not t.due(now):
            return
        offset = None if detection is None else (detection.dx_px, detection.dy_px)
        sample = StatusSample(phase, snap.height_m, offset, deck_offset_ne_m(tracker, now), action)
        t.show(format_status_line(sample), now)

    def waiting(
        self, what: str, timeout_s: float, detail: Callable[[], str] | None = None
    ) -> WaitLine:
        """``async with operator.waiting("vehicle health", 60, problems):`` the wait's bar."""
        return WaitLine(self.terminal, what, timeout_s, detail)
