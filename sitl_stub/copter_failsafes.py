"""ArduCopter's GCS failsafe: whose heartbeats count, when it trips, what it does. Pure.

Measured on ArduCopter SITL (docs/FACTS.md §7): ``FS_GCS_ENABLE`` (default 0: nothing) watches
HEARTBEATs from ``MAV_GCS_SYSID`` (default 255) only, and is skipped entirely while that id has
never been heard; with the ids matched, 5 s of silence (``FS_GCS_TIMEOUT``) → RTL, or LAND with
``FS_GCS_ENABLE=5``; on the ground it is announced ("GCS Failsafe") with no action::

    NEVER_HEARD ──heartbeat from MAV_GCS_SYSID──► OK ──silent > FS_GCS_TIMEOUT──► LOST
                                                  ▲    (FS_GCS_ENABLE ≠ 0)        │
                                                  └──────── heartbeat ────────────┘

It trips once per outage (``LOST`` until a heartbeat returns: "GCS Failsafe Cleared").
"""

from __future__ import annotations

import enum

from sitl_stub.copter_modes import FS_OPTION_CONTINUE_IF_LANDING, GCS_FAILSAFE_MODES, CopterMode
from sitl_stub.params import ParamTable


class GcsLink(enum.Enum):
    NEVER_HEARD = "never heard"
    OK = "ok"
    LOST = "lost"


class GcsFailsafe:
    def __init__(self, params: ParamTable) -> None:
        self.params = params
        self.state = GcsLink.NEVER_HEARD
        self.last_heartbeat_t_s: float | None = None

    def heard(self, sysid: int, t_s: float) -> bool:
        """A HEARTBEAT from ``sysid``; True when it ends an outage."""
        if sysid != int(self.params.get("MAV_GCS_SYSID")):
            return False
        regained = self.state == GcsLink.LOST
        self.state, self.last_heartbeat_t_s = GcsLink.OK, t_s
        return regained

    def trips(self, t_s: float) -> bool:
        """True once, at the moment the link counts as lost."""
        if self.state != GcsLink.OK or int(self.params.get("FS_GCS_ENABLE")) == 0:
            return False
        assert self.last_heartbeat_t_s is not None
        if t_s - self.last_heartbeat_t_s <= self.params.get("FS_GCS_TIMEOUT"):
            return False
        self.state = GcsLink.LOST
        return True

    def action(self, armed: bool, flying: bool, mode: CopterMode) -> CopterMode | str | None:
        """What a trip does: a mode, ``"disarm"`` (armed on the ground) or None (announce only:
        disarmed, or landing with FS_OPTIONS "continue if landing")."""
        if not armed:
            return None
        if not flying:
            return "disarm"
        options = int(self.params.get("FS_OPTIONS"))
        if mode == CopterMode.LAND and options & FS_OPTION_CONTINUE_IF_LANDING:
            return None
        return GCS_FAILSAFE_MODES.get(int(self.params.get("FS_GCS_ENABLE")), CopterMode.RTL)
