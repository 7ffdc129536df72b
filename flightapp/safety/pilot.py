"""Pilot override: a flight mode we did not ask for means someone else has the vehicle (the pilot
on the RC or a ground station, or the autopilot's own failsafe). We stop commanding at once and
never command again in this flight.

The mission says which mode(s) it expects each tick. When that changes, the vehicle still shows
the old mode for up to a heartbeat period (1 Hz), so the previous expectation is accepted for
``mode_change_grace_s``; any third mode is an override at once::

    WATCHING ──armed, mode ∉ expected (∪ previous expected within the grace)──► OVERRIDDEN
    OVERRIDDEN: RELEASE, latched (terminal)

One exception: the autopilot's link-loss failsafe. A link fault cuts our setpoints as well as
its telemetry, and PX4 leaves OFFBOARD ``COM_OF_LOSS_T`` (1 s) after the last setpoint for the
mode of ``COM_OBL_RC_ACT``. So a HOLD, RETURN_TO_LAUNCH or LAND that shows during a link fault
(telemetry at least ``FAILSAFE_GAP_S`` old, or the link lost), or within ``mode_change_grace_s``
of its end, is taken for that failsafe and not for a pilot (``failsafe_mode``): the supervisor
treats it as a handover the autopilot made, which it may still escalate (fault campaign flight
176: a LAND of ours was lost in a 5 s link cut at 1.4 m, PX4's failsafe held, and the app
released a vehicle hovering over the deck). It is accepted while the vehicle stays in that
mode. A pilot who picks one of these three modes during a link fault is taken for the failsafe
too: nothing in the telemetry tells them apart.

A fault of the uplink alone (our setpoints lost, telemetry fine: a one-way radio failure, or a
flood of malformed frames at the autopilot's port, whose MAVLink parser keeps its state from
one datagram to the next, fault campaign flight 126) shows no gap. There PX4's own word tells:
it announces each failsafe of its own in a CRITICAL STATUSTEXT beginning "Failsafe activated"
(``FAILSAFE_TEXTS``, docs/FACTS.md §7), sent before the 1 Hz heartbeat shows the new mode. A
HOLD, RETURN_TO_LAUNCH or LAND that shows within ``mode_change_grace_s`` of that announcement
is the failsafe's too, once: the next change of mode needs an announcement of its own (PX4
announces each escalation), so a pilot who answers the failsafe, even with HOLD, is a pilot.
MAVSDK delivers the text and the mode on streams of their own, in no promised order: PX4 sends
the text at once and the mode with its next 1 Hz heartbeat, so the text comes first, but the
stub sends both in the same instant, and a mode that reaches the cache first is released as a
pilot's (safe; the pilot is needed). (A wait for the text before releasing was tried and taken
out before it was flown: its stop verdict from this rule would have made precision landing take
the vehicle back, and could stick.) This takes every
announced PX4 failsafe (battery, geofence, data link, offboard loss) for the autopilot's
handover, which the supervisor latches and may escalate: over the deck in the final descent,
LAND. ArduCopter announces its failsafes too, in words of its own (``ARDUPILOT_FAILSAFE``:
"GCS Failsafe", "Battery Failsafe", "EKF Failsafe: changed to LAND Mode"); they count the
same way. A failsafe that is not announced (an announcement lost; ArduCopter's dead-reckoning
and fence failsafes, whose words are not read) is taken for a pilot, and released.

OFFBOARD after a handover of ours is not a pilot either. PX4's offboard and position loss are
mode fallbacks that keep OFFBOARD the intended mode, and the first setpoint that arrives again
puts the vehicle back in OFFBOARD (docs/FACTS.md §7); our handover's mode command would have
made its mode the intended one. So OFFBOARD then means that command never took effect, and the
setpoints that brought the vehicle back are ours: MAVSDK's stream of the last one (a zero
setpoint, sent before every handover) went on through a two-way cut, which hides the
failsafe's heartbeat from it (``offboard_again``; the supervisor sends the handover again).

PX4's position fallback ends in silence. Without a position estimate PX4 refuses Hold, Return
and Land, and descends blind (shown as LAND, announced); once the estimate is back it goes to
the intended mode's fallback, HOLD (``COM_OBL_RC_ACT`` 5) when our setpoints have stopped, with
no new announcement (PX4 announces escalations only; docs/FACTS.md §7). So a HOLD, RETURN or
LAND within ``mode_change_grace_s`` of the vehicle's position coming back is the autopilot's
too (``position_back_t``), as is one that shows while the position is still reported lost (the
1 Hz health report lags the mode; a pilot's HOLD would be refused then). A pilot who picks one
of them in those 3 s is taken for it.

Checked only while armed: before arming, modes change as part of arming (MAVSDK switches some
modes itself) and nothing is commanded.
"""

from __future__ import annotations

import math
import re
from enum import StrEnum

from flightapp.safety.config import SafetyConfig
from flightapp.safety.types import MODE_ACTIONS, Rule, SafetyAction, Verdict

OFFBOARD = "OFFBOARD"

FAILSAFE_GAP_S = 1.0
"""A telemetry gap at least this long (or a lost link) may have let the autopilot's offboard-loss
failsafe act: PX4's ``COM_OF_LOSS_T`` default, 1 s without a setpoint (docs/FACTS.md §7). A
shorter gap cannot have, so a HOLD after it is a pilot's."""


FAILSAFE_TEXTS = ("Failsafe activated",)
"""How PX4 begins the STATUSTEXT of a failsafe of its own (commander's failsafe framework,
``notifyUser``: "Failsafe activated" on every action but a warning, "Failsafe activated:
entering Hold for N seconds" on a delayed one; docs/FACTS.md §7)."""

ARDUPILOT_FAILSAFE = re.compile(
    r"(?:[A-Za-z0-9+]+ )+Failsafe(?: - .+)?"  # announce_failsafe: "GCS Failsafe - Disarming"
    r"|EKF Failsafe: changed to .+"  # ekf_check.cpp, after its mode change
    r"|Failsafe: .+"  # the terrain failsafe: "Failsafe: Terrain data missing"
)
"""ArduCopter's failsafe announcements (docs/FACTS.md §7, read in ``ArduCopter/events.cpp`` and
``ekf_check.cpp``): ``announce_failsafe`` says "<type> Failsafe" (Radio, GCS, Battery, ...),
or "<type> Failsafe - <what it does instead>", at WARNING before the action; the EKF failsafe
says "EKF Failsafe: changed to <mode> Mode" after it. "... Failsafe Cleared" is not one."""


HOLD_DELAY = re.compile(r"entering Hold for (\d+(?:\.\d+)?) seconds")
"""PX4's delayed failsafe (``COM_FAIL_ACT_T`` > 0): it holds this long, then acts."""


def announced_hold_s(text: str) -> float:
    """The hold a failsafe announcement says comes before its action (0: none said)."""
    m = HOLD_DELAY.search(text)
    return float(m.group(1)) if m else 0.0


def announces_failsafe(text: str) -> bool:
    """``text``: a STATUSTEXT as the telemetry cache keeps it (``"CRITICAL: Failsafe activated"``)
    or bare."""
    bodies = (text, text.partition(": ")[2])
    return any(
        body.lstrip().startswith(FAILSAFE_TEXTS) or ARDUPILOT_FAILSAFE.fullmatch(body.strip())
        for body in bodies
    )


class PilotState(StrEnum):
    WATCHING = "watching"
    OVERRIDDEN = "overridden"


class PilotOverride:
    def __init__(self, config: SafetyConfig) -> None:
        self.config = config
        self.state = PilotState.WATCHING
        self._expected: frozenset[str] = frozenset()
        self._previous: frozenset[str] = frozenset()
        self._changed_t = 0.0
        self._why = ""
        self.failsafe_mode: str | None = None
        """The mode the autopilot's failsafe switched to, while the vehicle shows it."""
        self.failsafe_announced = False
        """``failsafe_mode`` was told by the autopilot's announcement, not by a link fault."""
        self.failsafe_since_t = -math.inf
        """When the vehicle was first seen in ``failsafe_mode``."""
        self._said_used = -math.inf
        """The announcement that explained a mode change already: a later change (the pilot
        answering the failsafe, say with HOLD) needs an announcement of its own."""
        self.offboard_again = False
        """The vehicle shows OFFBOARD after a handover of ours that has not shown: it did not
        arrive."""

    def update(
        self,
        now: float,
        observed: str,
        expected: frozenset[str],
        check: bool,
        link_fault_t: float = -math.inf,
        failsafe_said_t: float = -math.inf,
        handed_over: bool = False,
        position_back_t: float = -math.inf,
        position_ok: bool = True,
    ) -> None:
        """``expected``: upper-case mode names; ``check``: armed and past the ground phase;
        ``link_fault_t``: the last tick of a link fault (``FAILSAFE_GAP_S``);
        ``failsafe_said_t``: when the autopilot last announced a failsafe (``FAILSAFE_TEXTS``);
        ``handed_over``: a handover of ours is latched and none of ours has shown yet (the
        supervisor's; only then can OFFBOARD mean it never arrived); ``position_back_t``: when
        the vehicle's position estimate last came back after a loss; ``position_ok``: the
        estimate as last reported (SYS_STATUS, 1 Hz: it may lag the mode)."""
        if expected != self._expected:
            self._previous, self._expected, self._changed_t = self._expected, expected, now
        self.offboard_again = False
        if self.state == PilotState.OVERRIDDEN or not check:
            return
        mode = observed.strip().upper()
        if handed_over and mode == OFFBOARD:
            self.failsafe_mode, self.offboard_again = None, True
            return
        if mode != self.failsafe_mode:
            self.failsafe_mode = None
        if mode in self._expected:
            self._previous = frozenset()  # the change we asked for has shown: grace over
            return
        grace = self.config.mode_change_grace_s
        if now - self._changed_t <= grace and mode in self._previous:
            return
        if mode == self.failsafe_mode:
            return
        if mode in MODE_ACTIONS:
            linked = now - link_fault_t <= grace
            said = failsafe_said_t > self._said_used and now - failsafe_said_t <= grace
            # the position fallback's silent end; a mode PX4 cannot run without a position, shown
            # while our report still says lost, is the report lagging that end
            restored = now - position_back_t <= grace or not position_ok
            if linked or said or restored:
                self.failsafe_mode, self.failsafe_announced = mode, not linked
                self.failsafe_since_t = now
                if said:
                    self._said_used = failsafe_said_t  # one announcement, one mode change
                return
        wanted = "/".join(sorted(self._expected)) or "nothing"
        self.state = PilotState.OVERRIDDEN
        self._why = f"flight mode {mode or '?'} is not ours (expected {wanted})"

    @property
    def failsafe_action(self) -> SafetyAction | None:
        """The handover the autopilot's failsafe made (None: none, or the vehicle left it)."""
        return None if self.failsafe_mode is None else MODE_ACTIONS[self.failsafe_mode]

    def verdict(self) -> Verdict | None:
        if self.state != PilotState.OVERRIDDEN:
            return None
        return Verdict(
            Rule.PILOT,
            SafetyAction.RELEASE,
            f"pilot override: {self._why}; no more commands in this flight",
        )
