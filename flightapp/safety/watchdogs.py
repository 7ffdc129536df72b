"""Watchdogs on the inputs the landing depends on: the link, the camera, the estimator, the
battery. Each is a small state machine fed once per tick; ``verdict`` says what it wants.

Link (what can the app still do when the link is bad? Commands may not arrive, and MAVSDK keeps
resending the last setpoint through the outage, docs/FACTS.md §4. So: first replace that setpoint
with a stop; if the link is lost, ask for HOLD and rely on the autopilot's own failsafe: PX4
COM_OF_LOSS_T → COM_OBL_RC_ACT once setpoints stop, NAV_DLL_ACT; ArduPilot GUID_TIMEOUT)::

    OK ──telemetry > telemetry_timeout_s──► DEGRADED (STOP) ──fresh──► OK
    OK / DEGRADED ──is_connected False, heartbeat > heartbeat_timeout_s,
                    or telemetry > link_lost_s──► LOST (HOLD) ──all fresh──► OK (HOLD stays latched)

Camera (no frame at all; a frame without the boat is the target tracker's business)::

    OK ──no frame for camera_timeout_s──► BLIND (CLIMB_SEARCH) ──a frame──► OK
    BLIND ──camera_recover_s more──► DEAD (HOLD, then RETURN after give_up_hold_s) terminal

Estimator (PX4 blind-lands on position loss in offboard: over water that is a ditching)::

    HEALTHY ──position/home not ok or NaN pose──► SUSPECT (STOP) ──healthy──► HEALTHY
    SUSPECT ──estimator_grace_s──► FAILED (estimator_action: HOLD by default)

Battery (a level never clears: an unloaded pack recovers voltage, not charge)::

    NORMAL ──below warn for battery_debounce_s──► LOW (RETURN; in the final descent: carry on)
    NORMAL / LOW ──below critical for the debounce──► CRITICAL (over the deck: LAND; else RETURN)
"""

from __future__ import annotations

from enum import StrEnum

from flightapp.safety.config import SafetyConfig
from flightapp.safety.types import Rule, SafetyAction, Verdict


class LinkState(StrEnum):
    OK = "ok"
    DEGRADED = "degraded"
    LOST = "lost"


def link_state(
    c: SafetyConfig, link_ok: bool, telemetry_age_s: float, heartbeat_age_s: float
) -> tuple[LinkState, str]:
    """The one link-loss rule: the state and why (the supervisor's rule and the mission's
    handover fallback both ask it)."""
    if not link_ok:
        return LinkState.LOST, "MAVSDK reports the vehicle disconnected"
    if heartbeat_age_s > c.heartbeat_timeout_s:
        why = f"no heartbeat for {heartbeat_age_s:.1f} s (> {c.heartbeat_timeout_s:g} s)"
        return LinkState.LOST, why
    if telemetry_age_s > c.link_lost_s:
        return LinkState.LOST, f"telemetry {telemetry_age_s:.1f} s old (> {c.link_lost_s:g} s)"
    if telemetry_age_s > c.telemetry_timeout_s:
        why = f"telemetry {telemetry_age_s:.2f} s old (> {c.telemetry_timeout_s:g} s)"
        return LinkState.DEGRADED, why
    return LinkState.OK, ""


class LinkWatchdog:
    """Lost: HOLD (latched by the supervisor). Back for ``give_up_hold_s`` after a loss: RETURN,
    while commands can arrive. The landing was abandoned at the loss; without this a HOLD on a
    lossy link (three 1 Hz heartbeats missed in a row) hovered until the pilot or the battery
    (fault campaign: 2 of 12 flights at 25 % loss; PX4's default ``NAV_DLL_ACT`` 0 does nothing)."""

    def __init__(self, config: SafetyConfig) -> None:
        self.config = config
        self.state = LinkState.OK
        self._why = ""
        self._lost_seen = False
        self._ok_since: float | None = None
        """Since when the link has been OK again after a loss."""

    def update(
        self, now: float, link_ok: bool, telemetry_age_s: float, heartbeat_age_s: float
    ) -> None:
        """Ages are already sanitised: NaN arrives here as inf."""
        self.state, self._why = link_state(self.config, link_ok, telemetry_age_s, heartbeat_age_s)
        if self.state == LinkState.LOST:
            self._lost_seen, self._ok_since = True, None
        elif self.state != LinkState.OK:
            self._ok_since = None
        elif self._lost_seen and self._ok_since is None:
            self._ok_since = now

    def verdict(self, now: float) -> Verdict | None:
        back = self._ok_since
        if back is not None and now - back >= self.config.give_up_hold_s:
            return Verdict(
                Rule.LINK,
                SafetyAction.RETURN,
                f"link back for {now - back:.1f} s after a loss: the landing was abandoned; "
                "returning while commands arrive",
            )
        if self.state == LinkState.DEGRADED:
            return Verdict(Rule.LINK, SafetyAction.STOP, f"link degraded: {self._why}; stopping")
        if self.state == LinkState.LOST:
            return Verdict(
                Rule.LINK,
                SafetyAction.HOLD,
                f"link lost: {self._why}; commands may not arrive: asking for HOLD, "
                "the autopilot's own link-loss failsafe covers the rest",
            )
        return None


class CameraState(StrEnum):
    OK = "ok"
    BLIND = "blind"
    DEAD = "dead"


class CameraWatchdog:
    def __init__(self, config: SafetyConfig) -> None:
        self.config = config
        self.state = CameraState.OK
        self._last_frame_t: float | None = None
        self._watch_start: float | None = None
        self._since = 0.0
        self._dark_s = 0.0

    def update(self, now: float, watching: bool, frame_age_s: float | None) -> None:
        """``watching``: an offboard phase (the camera is needed). ``frame_age_s``: the newest
        frame's age, None if there is none."""
        if frame_age_s is not None:
            self._last_frame_t = now - frame_age_s  # the latest report wins (the darker, if odd)
        if self.state == CameraState.DEAD:
            return
        if not watching:
            self.state, self._watch_start = CameraState.OK, None
            return
        if self._watch_start is None:
            self._watch_start = now
        ref = self._last_frame_t if self._last_frame_t is not None else self._watch_start
        self._dark_s = now - ref
        c = self.config
        if self._dark_s > c.camera_timeout_s + c.camera_recover_s:
            self.state, self._since = CameraState.DEAD, now
        elif self._dark_s > c.camera_timeout_s:
            self.state = CameraState.BLIND
        else:
            self.state = CameraState.OK

    def verdict(self, now: float) -> Verdict | None:
        c = self.config
        if self.state == CameraState.BLIND:
            return Verdict(
                Rule.CAMERA,
                SafetyAction.CLIMB_SEARCH,
                f"camera blind: no frame for {self._dark_s:.1f} s (> {c.camera_timeout_s:g} s); "
                "stopping and climbing while it may come back",
            )
        if self.state == CameraState.DEAD:
            total = c.camera_timeout_s + c.camera_recover_s
            why = f"camera dead: no frame for more than {total:g} s"
            if now - self._since < c.give_up_hold_s:
                return Verdict(Rule.CAMERA, SafetyAction.HOLD, f"{why}; holding")
            return Verdict(Rule.CAMERA, SafetyAction.RETURN, f"{why}; returning")
        return None


class EstimatorState(StrEnum):
    HEALTHY = "healthy"
    SUSPECT = "suspect"
    FAILED = "failed"


class EstimatorMonitor:
    def __init__(self, config: SafetyConfig) -> None:
        self.config = config
        self.state = EstimatorState.HEALTHY
        self._since = 0.0
        self._why = ""

    def update(self, now: float, position_ok: bool, home_ok: bool, pose_finite: bool) -> None:
        problems = [
            text
            for bad, text in (
                (not position_ok, "position estimate not ok"),
                (not home_ok, "no home position"),
                (not pose_finite, "NaN/inf position or velocity"),
            )
            if bad
        ]
        if not problems:
            self.state = EstimatorState.HEALTHY
            return
        self._why = ", ".join(problems)
        if self.state == EstimatorState.HEALTHY:
            self.state, self._since = EstimatorState.SUSPECT, now
        if self.state == EstimatorState.SUSPECT and now - self._since >= (
            self.config.estimator_grace_s
        ):
            self.state = EstimatorState.FAILED

    def verdict(self, now: float) -> Verdict | None:
        if self.state == EstimatorState.SUSPECT:
            return Verdict(
                Rule.ESTIMATOR,
                SafetyAction.STOP,
                f"estimator unhealthy ({self._why}) for {now - self._since:.2f} s; stopping",
            )
        if self.state == EstimatorState.FAILED:
            action = self.config.estimator_action
            return Verdict(
                Rule.ESTIMATOR,
                action,
                f"estimator unhealthy ({self._why}) for {now - self._since:.1f} s: "
                f"{action.name} before the autopilot's blind land",
            )
        return None


class BatteryLevel(StrEnum):
    NORMAL = "normal"
    LOW = "low"
    CRITICAL = "critical"


class BatteryMonitor:
    def __init__(self, config: SafetyConfig) -> None:
        self.config = config
        self.level = BatteryLevel.NORMAL
        self._below_warn_since: float | None = None
        self._below_critical_since: float | None = None
        self._reading = "unknown"

    def update(self, now: float, frac: float | None, volts: float | None) -> None:
        c = self.config
        if frac is None and volts is None:
            return  # unknown: keep the level; preflight refuses to fly without a reading
        self._reading = " / ".join(
            part
            for part in (
                None if frac is None else f"{frac:.0%}",
                None if volts is None else f"{volts:.2f} V",
            )
            if part is not None
        )
        warn = _below(frac, c.battery_warn_frac) or _below(volts, c.battery_warn_v)
        critical = _below(frac, c.battery_critical_frac) or _below(volts, c.battery_critical_v)
        self._below_warn_since = _since(self._below_warn_since, warn, now)
        self._below_critical_since = _since(self._below_critical_since, critical, now)
        if _held(self._below_critical_since, now, c.battery_debounce_s):
            self.level = BatteryLevel.CRITICAL
        elif self.level == BatteryLevel.NORMAL and _held(
            self._below_warn_since, now, c.battery_debounce_s
        ):
            self.level = BatteryLevel.LOW

    def verdict(self, over_deck: bool) -> Verdict | None:
        if self.level == BatteryLevel.CRITICAL:
            if over_deck:
                return Verdict(
                    Rule.BATTERY,
                    SafetyAction.LAND,
                    f"battery critical ({self._reading}) over the deck: landing now",
                )
            return Verdict(
                Rule.BATTERY,
                SafetyAction.RETURN,
                f"battery critical ({self._reading}), not over the deck: returning",
            )
        if self.level == BatteryLevel.LOW and not over_deck:
            return Verdict(Rule.BATTERY, SafetyAction.RETURN, f"battery low ({self._reading})")
        return None  # LOW in the final descent: finishing the landing is the quickest way down


def _below(value: float | None, threshold: float | None) -> bool:
    return value is not None and threshold is not None and value < threshold


def _since(previous: float | None, condition: bool, now: float) -> float | None:
    if not condition:
        return None
    return now if previous is None else previous


def _held(since: float | None, now: float, duration_s: float) -> bool:
    return since is not None and now - since >= duration_s
