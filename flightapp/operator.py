"""What the operator sees, the pure part: the STATUSTEXT for the ground station and the terminal
line (the I/O that shows them is ``flightapp.operator_link``). No I/O; time is passed in.

- ``status_message(kind, fields)``: which flight-log events the ground station hears, with
  which severity and text (``fit_text``: ASCII, at most ``MAX_TEXT_CHARS``, cut at a word);
- ``StatusTextLimiter``: at most ``MAX_PER_WINDOW`` messages per ``WINDOW_S``, coalescing the
  rest so that the most important message is never the one dropped;
- ``format_status_line(sample, width)``: the terminal line (phase, height, the detection's
  offset, the estimator's deck, the supervisor's action);
- ``format_wait_line(what, elapsed_s, timeout_s, detail)``: the terminal line of a long wait
  (the autopilot's connection, its health, the take-off): a bar toward the wait's limit.
"""

from __future__ import annotations

import enum
import math
import unicodedata
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from flightapp.policy.track import TargetTracker

MAX_TEXT_CHARS = 49
"""STATUSTEXT's text field holds 50 characters, but MAVSDK 4.1.0's ``send_status_text`` splits
a text of exactly 50 into two frames (the second empty, chunk 1; observed against a pymavlink
listener, 2026-12-15): 49 ASCII characters is the longest that goes out as one frame."""
MAX_PER_WINDOW = 2
WINDOW_S = 1.1
"""At most 2 per second at the ground station, with 0.1 s for the send's own latency (executor
thread, link), so that a receiver timing arrivals still never counts 3 in a second."""
MAX_PENDING = 6
"""Messages waiting for a slot (3 s at 2 per second); beyond that the least important goes."""


class Severity(enum.IntEnum):
    """MAV_SEVERITY: lower is more important."""

    EMERGENCY = 0
    ALERT = 1
    CRITICAL = 2
    ERROR = 3
    WARNING = 4
    NOTICE = 5
    INFO = 6
    DEBUG = 7


@dataclass(frozen=True)
class StatusMessage:
    severity: Severity
    text: str
    """ASCII, at most ``MAX_TEXT_CHARS`` (``StatusMessage.of`` fits it)."""
    key: str | None = None
    """Messages with one key supersede each other (the newest phase); None: never coalesced."""

    @classmethod
    def of(cls, severity: Severity, text: str, key: str | None = None) -> StatusMessage:
        return cls(severity, fit_text(text), key)


_SHORTER = (
    (" = ", "="),
    ("unsafe failsafe parameters: ", "failsafe "),
    ("vehicle health: not ready to arm within", "not ready to arm in"),
    ("the autopilot does nothing on data-link loss", "no action on link loss"),
    ("ground-station link loss", "GCS link loss"),
)
"""Long phrases of the app's reasons said shorter (the field is small)."""


def fit_text(text: str, limit: int = MAX_TEXT_CHARS) -> str:
    """ASCII (a non-ASCII character would take two or more of the field's bytes), whitespace
    collapsed, at most ``limit`` characters: cut at a word boundary with ".." when too long."""
    for long, short in _SHORTER:
        text = text.replace(long, short)
    text = text.replace("→", "->").replace("°", " deg")
    text = unicodedata.normalize("NFKD", text).encode("ascii", "ignore").decode("ascii")
    text = " ".join(text.split())
    if len(text) <= limit:
        return text
    cut = text[: limit - 2]
    space = cut.rfind(" ")
    if space >= limit // 2:  # a word boundary not too far back
        cut = cut[:space]
    return cut.rstrip(" :;,.-") + ".."


# -- which events the ground station hears ---------------------------------------------------------
_PHASE_TEXT = {
    "arm": "Arming",
    "takeoff": "Taking off",
    "acquire": "Searching for the boat",
    "track": "Boat in view: descending",
    "touchdown": "Touchdown",
}
"""Phases not here are told by another event: aborted by its handover, disarmed by the result."""
_RESULT = {
    "landed": (Severity.NOTICE, "Landed on the deck"),
    "aborted_safe": (Severity.WARNING, "Aborted safely"),
    "refused": (Severity.CRITICAL, "Refused"),
    "error": (Severity.CRITICAL, "Error"),
}


def status_message(kind: str, fields: Mapping[str, Any]) -> StatusMessage | None:
    """The STATUSTEXT for one flight-log event (``Mission._event``), or None if the ground
    station need not hear it. INFO: progress; NOTICE: a landing or a new attempt; WARNING: a
    handover, a safe state, a warning; ERROR: a fault; CRITICAL: a refusal, an error, a
    handover the autopilot refused or did not confirm."""
    S, f = Severity, fields
    action = str(f.get("action", "")).upper()
    reason = f.get("reason", "")
    if kind == "phase":
        text = _PHASE_TEXT.get(str(f.get("to")))
        return None if text is None else StatusMessage.of(S.INFO, text, "phase")
    if kind == "attempt" and f.get("number") == 1:
        return None  # the first attempt is the descent phase; only a new one is news
    if kind == "result":
        severity, head = _RESULT.get(str(f.get("outcome")), (S.CRITICAL, "Ended"))
        tail = "" if f.get("outcome") == "landed" else f": {reason}"
        return StatusMessage.of(severity, head + tail, "result")
    simple: dict[str, tuple[Severity, str, str | None]] = {
        "handover": (S.WARNING, f"Handover {action}: {reason}", None),
        "handover_refused": (S.CRITICAL, f"{action} refused: {f.get('error', '')}", None),
        "handover_fallback_skipped": (S.CRITICAL, "Link lost: autopilot failsafe has it", None),
        "safe_state": (S.WARNING, f"Stopping, {action}: {reason}", None),
        "safe_state_confirmed": (S.NOTICE, f"{action} confirmed", None),
        "safe_state_unconfirmed": (S.CRITICAL, f"{action} unconfirmed, mode {f.get('mode')}", None),
        "attempt": (S.NOTICE, f"Landing attempt {f.get('number')}", "attempt"),
        "fault": (S.ERROR, f"Fault: {f.get('error', '')}", "fault"),
        "watchdog": (S.WARNING, "Control loop stalled: stop sent", "watchdog"),
        "precland": (S.INFO, f"Autopilot precision landing {f.get('state', '')}", "precland"),
        "warning": (S.WARNING, str(f.get("text", "")), None),
        "check": (S.INFO, "Preflight check passed", "result"),
        "failsafe_fix": (S.NOTICE, "Setting " + " ".join(f"{k}={v}" for k, v in f.items()), None),
    }
    if kind not in simple:
        return None
    severity, text, key = simple[kind]
    msg = StatusMessage.of(severity, text, key)
    return msg if msg.text else None


# -- the rate limit --------------------------------------------------------------------------------
class StatusTextLimiter:
    """Decides which message goes out when. ``submit`` at any rate; ``release(now)`` returns the
    next message to send, or None::

        submit ──► pending (≤ MAX_PENDING) ──release──► sent (≤ MAX_PER_WINDOW per WINDOW_S)

    1. A message replaces a pending one with the same key if it is at least as important (a
       phase superseded before it went out is not news; a handover is never replaced by a phase).
    2. Over ``MAX_PENDING``, the least important pending message is dropped (the oldest of
       equals): the most important (and, among equals, the newest) is never the one dropped.
    3. A message goes only while fewer than ``MAX_PER_WINDOW`` went in the last ``WINDOW_S``;
       the most important pending goes first, equals in the order they came.
    """

    def __init__(self) -> None:
        self.pending: list[StatusMessage] = []
        self.sent_t: list[float] = []
        """Times of the recent sends (at most ``MAX_PER_WINDOW``)."""
        self.dropped = 0

    def submit(self, msg: StatusMessage) -> None:
        for i, old in enumerate(self.pending):
            if msg.key is not None and old.key == msg.key and msg.severity <= old.severity:
                del self.pending[i]
                self.dropped += 1
                break
        self.pending.append(msg)
        if len(self.pending) > MAX_PENDING:
            worst = max(range(len(self.pending)), key=lambda i: (self.pending[i].severity, -i))
            del self.pending[worst]
            self.dropped += 1

    def next_slot_t(self) -> float:
        """The earliest time a message may go (now or in the past: at once)."""
        if len(self.sent_t) < MAX_PER_WINDOW:
            return -math.inf
        return self.sent_t[-MAX_PER_WINDOW] + WINDOW_S

    def release(self, now: float) -> StatusMessage | None:
        if not self.pending or now < self.next_slot_t():
            return None
        best = min(range(len(self.pending)), key=lambda i: (self.pending[i].severity, i))
        self.sent_t = [*self.sent_t, now][-MAX_PER_WINDOW:]
        return self.pending.pop(best)


# -- the terminal line -----------------------------------------------------------------------------
@dataclass(frozen=True)
class StatusSample:
    phase: str
    height_m: float | None
    offset_px: tuple[float, float] | None
    """The fresh detection's offset from the image centre (+x right, +y down), or None."""
    deck_ne_m: tuple[float, float] | None
    """The estimator's deck from the vehicle (north, east), or None (no estimator or estimate)."""
    action: str


def _finite(*values: float | None) -> bool:
    return all(v is not None and math.isfinite(v) for v in values)


def format_status_line(s: StatusSample, width: int = 100) -> str:
    """``TRACK     h   4.2 m  boat  +12  -30 px  deck  +0.8 N  +0.3 E m  continue``, at most
    ``width`` characters (a wrapped line could not be redrawn in place)."""
    h = f"{s.height_m:5.1f} m" if s.height_m is not None and _finite(s.height_m) else "    - m"
    off = s.offset_px
    boat = f"{off[0]:+4.0f} {off[1]:+4.0f} px" if off and _finite(*off) else "not seen"
    deck_ne = s.deck_ne_m
    deck = f"{deck_ne[0]:+5.1f} N {deck_ne[1]:+5.1f} E m" if deck_ne and _finite(*deck_ne) else "-"
    line = f"{s.phase.upper():<9} h {h}  boat {boat}  deck {deck}  {s.action}"
    return line[: max(0, width)]


WAIT_BAR_CELLS = 20


def format_wait_line(
    what: str, elapsed_s: float, timeout_s: float, detail: str = "", width: int = 100
) -> str:
    """``waiting for vehicle health [######--------------] 18 / 60 s  position, home``: how
    much of a wait's time limit has gone, at most ``width`` characters. The bar fills toward
    the limit, where the wait fails with its reason."""
    frac = min(1.0, max(0.0, elapsed_s / timeout_s)) if timeout_s > 0 else 1.0
    filled = round(frac * WAIT_BAR_CELLS)
    bar = "#" * filled + "-" * (WAIT_BAR_CELLS - filled)
    shown = min(max(0.0, elapsed_s), timeout_s) if timeout_s > 0 else max(0.0, elapsed_s)
    line = f"waiting for {what} [{bar}] {shown:3.0f} / {timeout_s:g} s"
    if detail:
        line += f"  {detail}"
    return line[: max(0, width)]


def deck_offset_ne_m(tracker: TargetTracker | None, now_s: float) -> tuple[float, float] | None:
    """The tracker's deck estimate from the vehicle's newest pose; None without either."""
    if tracker is None:
        return None
    est, pose = tracker.estimate(now_s), tracker.poses.newest
    if est is None or pose is None or est.lost:
        return None
    return (est.north_m - pose.north_m, est.east_m - pose.east_m)
