"""Every threshold of the safety supervisor, with its default and the reason for it.

Validated on construction: a NaN, inf, negative, mistyped or incoherent value raises
``SafetyConfigError`` naming the field, the value and what was expected. The mission maps its
YAML section onto these fields; ``SafetyConfigError.field`` lets it name its own key.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

from flightapp.defaults import CONTROL_PERIOD_S
from flightapp.safety.types import SafetyAction

HEARTBEAT_PERIOD_S = 1.0
"""PX4, ArduPilot and the stub send HEARTBEAT at 1 Hz: a shorter timeout fires between beats."""
CONTROL_TICK_S = CONTROL_PERIOD_S
"""The mission's 20 Hz tick: a setpoint timeout at or below it fires between two healthy ticks."""


class SafetyConfigError(ValueError):
    """A safety threshold that cannot be flown with."""

    def __init__(self, field_name: str, value: object, expected: str) -> None:
        super().__init__(f"safety config {field_name} = {value!r}: expected {expected}")
        self.field = field_name
        self.value = value
        self.expected = expected


_POSITIVE = {"check": "positive"}
_NON_NEGATIVE = {"check": "non_negative"}
_FRACTION = {"check": "fraction"}
_OPTIONAL_POSITIVE = {"check": "optional_positive"}
_COUNT = {"check": "count"}
_HANDOVER = {"check": "handover"}


@dataclass(frozen=True)
class SafetyConfig:
    # ── geofence ───────────────────────────────────────────────────────────────────────────
    fence_radius_m: float = field(default=30.0, metadata=_POSITIVE)
    """Horizontal radius around home: the paper's boat is within ±4 m; 30 m leaves room to search.
    The fence does not move with the boat: a boat that sails off takes the landing out of bounds."""
    fence_min_alt_m: float = field(default=1.0, metadata=_NON_NEGATIVE)
    """Floor above home when the boat is not below: lower over the water is a ditching."""
    fence_max_alt_m: float = field(default=40.0, metadata=_POSITIVE)
    """Ceiling above home: far under the 120 m legal limit; the boat is a few pixels above ~40 m."""
    fence_margin_m: float = field(default=1.0, metadata=_NON_NEGATIVE)
    """Commands are clamped to stop this far inside each bound: the velocity loop lags ~0.25 s."""
    decel_m_s2: float = field(default=2.0, metadata=_POSITIVE)
    """Braking assumed in the stopping distance v²/2a; below PX4's MPC_ACC_HOR default (margin)."""
    latency_s: float = field(default=0.2, metadata=_NON_NEGATIVE)
    """Setpoint to motion: PX4 reports ~150 ms, plus up to one 20 Hz tick."""
    fence_action: SafetyAction = field(default=SafetyAction.RETURN, metadata=_HANDOVER)
    """Predicted breach: RETURN (home is inside the fence) or HOLD."""
    fence_final_allowance_m: float = field(default=10.0, metadata=_NON_NEGATIVE)
    """In the final descent over the deck the landing is finished rather than handed over for
    the fence, until this far outside it: the handover there is a LAND, vertical, while a moving
    deck sails on (one came down on the hull's edge, docs/SAFETY.md); the final 1.5 m take about
    2 s, 4 m at 2 m/s. 0: the fence as everywhere else."""
    # ── setpoint limits ────────────────────────────────────────────────────────────────────
    max_horizontal_speed_m_s: float = field(default=2.0, metadata=_POSITIVE)
    """Cap on any horizontal command: 8x the paper's ±0.25 m/s; stopping distance 1 m at 2 m/s²."""
    max_descent_speed_m_s: float = field(default=1.0, metadata=_POSITIVE)
    """Cap on descent: PX4's MPC_Z_VEL_MAX_DN default; faster risks a hard touchdown on a deck."""
    max_climb_speed_m_s: float = field(default=2.0, metadata=_POSITIVE)
    """Cap on climb: well inside PX4's MPC_Z_VEL_MAX_UP (3 m/s)."""
    setpoint_timeout_s: float = field(default=0.3, metadata=_POSITIVE)
    """Control loop silent this long → zero velocity: MAVSDK would resend the last one forever."""
    nan_window_s: float = field(default=1.0, metadata=_POSITIVE)
    """Window in which NaN/inf proposals are counted."""
    nan_max_in_window: int = field(default=5, metadata=_COUNT)
    """This many NaN/inf proposals within the window → HOLD: the model is broken, not glitching."""
    # ── lost target and attempts (the paper's episodes) ────────────────────────────────────
    max_frame_age_s: float = field(default=0.3, metadata=_POSITIVE)
    """A detection older than this is not "fresh": 0.25 m/s for 0.3 s is 7.5 cm of drift."""
    lost_timeout_s: float = field(default=1.0, metadata=_POSITIVE)
    """No fresh detection this long → the attempt ends; bridges detector dropouts (a few frames)."""
    lost_stop_s: float = field(default=0.5, metadata=_NON_NEGATIVE)
    """Brake this long before climbing: two time constants of the velocity loop."""
    reacquire_confirm_s: float = field(default=0.3, metadata=_NON_NEGATIVE)
    """Fresh detections this long before the descent resumes: one glint must not restart it."""
    climb_speed_m_s: float = field(default=1.0, metadata=_POSITIVE)
    """Climb rate toward the search altitude while re-acquiring (widens the view)."""
    search_altitude_m: float = field(default=10.0, metadata=_POSITIVE)
    """Re-acquire altitude above home: PX4 PLD_SRCH_ALT."""
    search_wait_s: float = field(default=10.0, metadata=_POSITIVE)
    """At the search altitude with no boat this long → give up: PX4 PLD_SRCH_TOUT."""
    max_attempts: int = field(default=10, metadata=_COUNT)
    """Landing attempts before giving up (HOLD, then RETURN): the paper's 10 episodes."""
    acquire_timeout_s: float = field(default=120.0, metadata=_POSITIVE)
    """Searching this long without the mission starting a descent → give up: at 10 m a 60° camera
    sweeps ~11 m; covering the 30 m fence at 2 m/s takes about two minutes."""
    final_descent_height_m: float = field(default=0.6, metadata=_POSITIVE)
    """Below this over the deck, losing sight never aborts (the deck fills the view): ArduPilot
    PLND_ALT_MIN is 0.75 m."""
    final_steady_window_s: float = field(default=1.0, metadata=_POSITIVE)
    """The final descent goes down only on a steady approach: over this long, the controller's
    horizontal command ..."""
    final_steady_max_m_s: float = field(default=3.0, metadata=_POSITIVE)
    """... changed by at most this in all (the sum of each tick's change, m/s), else the descent
    pauses at the final height (or, in the final descent, the descent the supervisor flies). The
    shipped actor swinging ±1.4 m/s
    across the deck (3.7-10.5 m/s a second below 3 m, 10th-90th percentile) began the blind final
    metre and came down 4.5 m off, in the water; ``track`` onto a 2 m/s deck changed its command
    by 2.5 m/s a second at most (docs/SAFETY.md, "A steady approach"). A swing counts for a
    whole window after the last tick that showed one."""
    final_blind_descent_m_s: float = field(default=0.5, metadata=_POSITIVE)
    """Descent in the final descent when nothing is proposed (the boat out of view): under PX4's
    MPC_LAND_SPEED (0.7 m/s), so the touchdown stays soft; the last horizontal velocity is kept."""
    final_jump_max_m: float = field(default=0.3, metadata=_POSITIVE)
    """In the final descent a detection that puts the deck further than this (m, on the deck's
    plane) from the last admitted one is not flown by the pixel controllers
    (``flightapp/safety/jump_gate.py``; the tracker's estimator has its own gate): one
    false answer of the learned detector at 1 m, 0.8 m off, was flown to a touchdown 0.60 m
    from the deck centre (docs/SAFETY.md, "The final descent's jump gate")."""
    descent_cone_frac: float = field(default=0.35, metadata=_FRACTION)
    """Descent pauses while the boat is further off-centre than this fraction of the image's
    shorter half-axis: ≈2.5 m at 10 m with a 90° camera (ArduPilot PLND_XY_DIST_MAX); the paper's
    failures came from the boat near the image edge."""
    give_up_hold_s: float = field(default=2.0, metadata=_NON_NEGATIVE)
    """After giving up, HOLD this long before RETURN, so the pilot and the log see it happen."""
    # ── camera ─────────────────────────────────────────────────────────────────────────────
    camera_timeout_s: float = field(default=2.0, metadata=_POSITIVE)
    """No frame at all this long → the camera is blind: stop and climb (frames may come back)."""
    camera_recover_s: float = field(default=3.0, metadata=_POSITIVE)
    """Still blind this much longer → dead: HOLD, then RETURN. Long enough to reconnect a stream."""
    # ── link ───────────────────────────────────────────────────────────────────────────────
    telemetry_timeout_s: float = field(default=0.5, metadata=_POSITIVE)
    """Position/velocity older than this (10 missed 20 Hz messages) → stop: we fly blind."""
    link_lost_s: float = field(default=2.0, metadata=_POSITIVE)
    """Telemetry stale this long → the link is lost: HOLD and rely on the autopilot's failsafe."""
    heartbeat_timeout_s: float = field(default=2.5, metadata=_POSITIVE)
    """No HEARTBEAT this long → link lost; two missed 1 Hz beats, before MAVSDK's own 3.0 s."""
    # ── battery ────────────────────────────────────────────────────────────────────────────
    battery_warn_frac: float = field(default=0.30, metadata=_FRACTION)
    """Below this → RETURN: enough for RTL from the fence edge with a reserve."""
    battery_critical_frac: float = field(default=0.15, metadata=_FRACTION)
    """Below this → LAND if over the deck, else RETURN; PX4's own BAT_LOW_THR is 0.15."""
    battery_warn_v: float | None = field(default=None, metadata=_OPTIONAL_POSITIVE)
    """Optional pack voltage for the warn level (None: the fraction only; cell counts vary)."""
    battery_critical_v: float | None = field(default=None, metadata=_OPTIONAL_POSITIVE)
    """Optional pack voltage for the critical level."""
    battery_debounce_s: float = field(default=2.0, metadata=_NON_NEGATIVE)
    """Below a level this long before acting: a climb's voltage sag lasts less (1 Hz readings)."""
    # ── estimator ──────────────────────────────────────────────────────────────────────────
    estimator_grace_s: float = field(default=0.5, metadata=_NON_NEGATIVE)
    """Estimate unhealthy this long (stopped meanwhile) → hand over, before PX4 blind-lands."""
    estimator_action: SafetyAction = field(default=SafetyAction.HOLD, metadata=_HANDOVER)
    """HOLD: PX4 refuses Hold and Return alike while the estimate is lost (docs/FACTS.md §7),
    and takes HOLD first once it is back; RETURN would also need home."""
    # ── pilot, touchdown, shutdown ─────────────────────────────────────────────────────────
    mode_change_grace_s: float = field(default=3.0, metadata=_POSITIVE)
    """After we ask for a mode, the old one is still accepted this long: heartbeats come at 1 Hz
    and MAVSDK itself waits 3 s for OFFBOARD to show."""
    touchdown_confirm_s: float = field(default=0.5, metadata=_NON_NEGATIVE)
    """Landed this long over the deck before DISARM: a heave can flick the landed state."""
    shutdown_action: SafetyAction = field(default=SafetyAction.RETURN, metadata=_HANDOVER)
    """Ctrl-C / SIGTERM in the air and not over the deck: RETURN or HOLD (over the deck: LAND)."""

    def __post_init__(self) -> None:
        for f in fields(self):
            _check_field(f.name, getattr(self, f.name), f.metadata["check"])
        self._check_coherence()

    def _check_coherence(self) -> None:
        top = self.fence_max_alt_m - self.fence_margin_m
        rules: list[tuple[str, bool, str]] = [
            ("fence_max_alt_m", self.fence_max_alt_m > self.fence_min_alt_m,
             f"> fence_min_alt_m ({self.fence_min_alt_m})"),
            ("fence_margin_m", self.fence_margin_m < self.fence_radius_m / 2,
             f"< half of fence_radius_m ({self.fence_radius_m})"),
            ("search_altitude_m", self.fence_min_alt_m < self.search_altitude_m <= top,
             f"inside the fence: > fence_min_alt_m ({self.fence_min_alt_m}) and "
             f"<= fence_max_alt_m - fence_margin_m ({top})"),
            ("final_descent_height_m", self.final_descent_height_m < self.search_altitude_m,
             f"< search_altitude_m ({self.search_altitude_m})"),
            ("max_frame_age_s", self.max_frame_age_s < self.lost_timeout_s,
             f"< lost_timeout_s ({self.lost_timeout_s})"),
            ("climb_speed_m_s", self.climb_speed_m_s <= self.max_climb_speed_m_s,
             f"<= max_climb_speed_m_s ({self.max_climb_speed_m_s})"),
            ("final_blind_descent_m_s",
             self.final_blind_descent_m_s <= self.max_descent_speed_m_s,
             f"<= max_descent_speed_m_s ({self.max_descent_speed_m_s})"),
            ("battery_critical_frac", self.battery_critical_frac < self.battery_warn_frac,
             f"< battery_warn_frac ({self.battery_warn_frac})"),
            ("battery_critical_v",
             self.battery_warn_v is None or self.battery_critical_v is None
             or self.battery_critical_v < self.battery_warn_v,
             f"< battery_warn_v ({self.battery_warn_v})"),
            ("link_lost_s", self.link_lost_s > self.telemetry_timeout_s,
             f"> telemetry_timeout_s ({self.telemetry_timeout_s})"),
            ("heartbeat_timeout_s", self.heartbeat_timeout_s > HEARTBEAT_PERIOD_S,
             f"> {HEARTBEAT_PERIOD_S} s (heartbeats come at 1 Hz)"),
            ("setpoint_timeout_s", self.setpoint_timeout_s > CONTROL_TICK_S,
             f"> {CONTROL_TICK_S} s (one 20 Hz control tick)"),
        ]  # fmt: skip
        for name, ok, expected in rules:
            if not ok:
                raise SafetyConfigError(name, getattr(self, name), expected)


def _is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _check_field(name: str, value: object, check: str) -> None:
    if check == "handover":
        if not isinstance(value, SafetyAction) or value not in (
            SafetyAction.HOLD,
            SafetyAction.RETURN,
        ):
            raise SafetyConfigError(name, value, "SafetyAction.HOLD or SafetyAction.RETURN")
        return
    if check == "count":
        if not isinstance(value, int) or isinstance(value, bool) or value < 1:
            raise SafetyConfigError(name, value, "a whole number >= 1")
        return
    if check == "optional_positive" and value is None:
        return
    if not _is_number(value):
        raise SafetyConfigError(name, value, "a finite number")
    assert isinstance(value, int | float)
    if check in ("positive", "optional_positive") and value <= 0:
        raise SafetyConfigError(name, value, "a number > 0")
    if check == "non_negative" and value < 0:
        raise SafetyConfigError(name, value, "a number >= 0")
    if check == "fraction" and not 0 < value < 1:
        raise SafetyConfigError(name, value, "a fraction between 0 and 1 (exclusive)")
