"""The app with a fault of its own, for the fault campaign (``benchmarks/fault_campaign.py``).

``python benchmarks/fault_app.py land --config ...`` runs ``flightapp``'s own command line
unchanged (the ``flightapp`` package is whichever comes first on ``PYTHONPATH``: the campaign
points it at the tree it flies) with one fault armed, named by ``FLIGHTAPP_FAULT`` and set off by
SIGUSR2 (the runner sends it at the trigger tick):

- ``detector_exception``: the detector raises ``RuntimeError``, on every frame from then on
  (``FLIGHTAPP_FAULT_ONCE`` unset) or on the next frame only (``FLIGHTAPP_FAULT_ONCE=1``);
- ``nan_model``: every proposal of the steering (the controller or the policy) is NaN from then
  on, as a broken model's output would be.

The first time the fault fires, the wrapper writes the file ``FLIGHTAPP_FAULT_MARK`` names (if
set): the campaign's evidence that an armed fault really reached the app's path.

The product has no fault hooks: the wrapper patches two methods before the command line runs.
"""

from __future__ import annotations

import math
import os
import signal
import sys
from typing import Any

FAULTS = ("detector_exception", "nan_model")


class _Armed:
    on = False
    fired = 0


def _arm(*_: Any) -> None:
    _Armed.on = True


def _fire() -> None:
    """Count one firing; the first writes the mark file."""
    _Armed.fired += 1
    mark = os.environ.get("FLIGHTAPP_FAULT_MARK")
    if _Armed.fired == 1 and mark:
        with open(mark, "w", encoding="utf-8") as f:
            f.write(os.environ.get("FLIGHTAPP_FAULT", "") + "\n")


class _FaultyDetector:
    """The app's detector, raising while the fault is armed (once, or on every frame)."""

    def __init__(self, inner: Any, once: bool) -> None:
        self.inner, self.once = inner, once

    def detect(self, image: Any) -> Any:
        if _Armed.on and not (self.once and _Armed.fired):
            _fire()
            raise RuntimeError("injected detector fault (fault campaign)")
        return self.inner.detect(image)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)


def _patch_detector(once: bool) -> None:
    from flightapp.frame_intake import FrameIntake

    plain = FrameIntake.__init__

    def init(self: FrameIntake, *args: Any, **kwargs: Any) -> None:
        plain(self, *args, **kwargs)
        self.detector = _FaultyDetector(self.detector, once)

    FrameIntake.__init__ = init  # type: ignore[method-assign]


def _patch_steering() -> None:
    from flightapp.safety.types import VelocitySetpoint
    from flightapp.steering import Steering

    plain = Steering.propose

    def propose(self: Steering, *args: Any, **kwargs: Any) -> VelocitySetpoint | None:
        proposal = plain(self, *args, **kwargs)
        if not _Armed.on:
            return proposal
        _fire()
        nan = math.nan
        return VelocitySetpoint(nan, nan, nan, None if proposal is None else proposal.yaw_deg)

    Steering.propose = propose  # type: ignore[method-assign]


def main() -> int:
    fault = os.environ.get("FLIGHTAPP_FAULT", "")
    if fault not in FAULTS:
        print(f"FLIGHTAPP_FAULT={fault!r}: expected one of {', '.join(FAULTS)}", file=sys.stderr)
        return 2
    if fault == "detector_exception":
        _patch_detector(once=os.environ.get("FLIGHTAPP_FAULT_ONCE") == "1")
    else:
        _patch_steering()
    signal.signal(signal.SIGUSR2, _arm)
    from flightapp.cli import entry

    entry()  # the flightapp command's own exit (after a flight: os._exit with its code)


if __name__ == "__main__":
    raise SystemExit(main())
