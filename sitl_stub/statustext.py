"""What a ground station would show from the companion: every STATUSTEXT the stub receives goes
into the event log (kind ``statustext_received``), so a flight test can assert what the
operator saw, and that no message broke the limits.

One record per frame, as a ground station receives it: ``text`` (pymavlink's decoding, up to
the first NUL), ``length`` (its UTF-8 bytes: at most the field's 50), ``severity`` (the
MAV_SEVERITY name), the sender's ``sysid``/``compid``, and ``id``/``chunk_seq`` (MAVLink 2's
texts split over several frames; id 0: a text that fits one frame).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

Recorder = Callable[[str, dict[str, Any]], None]
"""(kind, fields) → the runner's event log."""

KIND = "statustext_received"


def received_fields(msg: Any) -> dict[str, Any]:
    """The record of one received STATUSTEXT frame."""
    text = msg.text if isinstance(msg.text, str) else msg.text.decode("utf-8", "replace")
    severity = int(msg.severity)
    names = mavlink2.enums["MAV_SEVERITY"]
    name = names[severity].name if severity in names else str(severity)
    return {
        "text": text,
        "length": len(text.encode("utf-8")),
        "severity": name.removeprefix("MAV_SEVERITY_"),
        "sysid": msg.get_srcSystem(),
        "compid": msg.get_srcComponent(),
        "id": int(getattr(msg, "id", 0)),
        "chunk_seq": int(getattr(msg, "chunk_seq", 0)),
    }


def recorder(record: Recorder) -> Callable[[Any], None]:
    """The ``MavlinkVehicle`` handler for STATUSTEXT: record it, nothing else."""

    def on_statustext(msg: Any) -> None:
        record(KIND, received_fields(msg))

    return on_statustext
