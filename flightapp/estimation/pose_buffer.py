"""A bounded history of the vehicle's state, to pair a detection with the pose at its capture.

A frame is captured, then travels and is processed for tens of milliseconds while the vehicle
moves and tilts; the detection must be turned into a ground position with the pose the camera had
when the frame was captured, not the pose when the detection is ready. The buffer keeps the last
``capacity`` samples and answers :meth:`PoseBuffer.at` for any time between them:

- position and velocity: linear interpolation between the two samples around ``t``;
- roll, pitch, yaw: interpolation along the shorter arc (yaw 179° → −179° passes through 180°,
  not through 0°), results wrapped to (−180°, 180°];
- a little beyond either end (``max_extrapolation_s``): the end sample, its position moved on by
  its velocity, its attitude held; further out: ``None`` (no guessing);
- across a gap wider than ``max_gap_s`` between two samples (a telemetry dropout): ``None``.

Units and frames are those of the app's telemetry (``flightapp.telemetry``): local NED in metres
and m/s, angles in degrees (yaw clockwise from north); times are whatever clock the caller uses,
in seconds (the mission's monotonic clock), injected, never read here.
"""

from __future__ import annotations

import bisect
import collections
import math
from dataclasses import dataclass, fields

from flightapp.telemetry import Attitude, PositionNed


def wrap_deg(a: float) -> float:
    """Wrap an angle to (−180, 180] degrees."""
    w = math.fmod(a + 180.0, 360.0)
    if w <= 0.0:
        w += 360.0
    return w - 180.0


def _lerp_angle_deg(a: float, b: float, f: float) -> float:
    """From ``a`` towards ``b`` along the shorter arc, fraction ``f``; wrapped to (−180, 180]."""
    d = wrap_deg(b - a)
    return wrap_deg(a + f * d)


@dataclass(frozen=True)
class PoseSample:
    """The vehicle's state at one instant (local NED, the autopilot's EKF frame)."""

    t_s: float
    north_m: float
    east_m: float
    down_m: float
    vn_m_s: float
    ve_m_s: float
    vd_m_s: float
    roll_deg: float
    pitch_deg: float
    yaw_deg: float
    """Heading, degrees clockwise from north."""

    @classmethod
    def from_telemetry(cls, t_s: float, position: PositionNed, attitude: Attitude) -> PoseSample:
        """From the telemetry cache's values (``flightapp.telemetry``), stamped ``t_s``."""
        return cls(
            t_s,
            position.north_m,
            position.east_m,
            position.down_m,
            position.vn_m_s,
            position.ve_m_s,
            position.vd_m_s,
            attitude.roll_deg,
            attitude.pitch_deg,
            attitude.yaw_deg,
        )

    def is_finite(self) -> bool:
        return all(math.isfinite(getattr(self, f.name)) for f in fields(self))


_LINEAR = ("north_m", "east_m", "down_m", "vn_m_s", "ve_m_s", "vd_m_s")
_ANGLES = ("roll_deg", "pitch_deg", "yaw_deg")


def interpolate(a: PoseSample, b: PoseSample, t_s: float) -> PoseSample:
    """The state at ``t_s`` between ``a`` and ``b`` (linear; angles along the shorter arc)."""
    span = b.t_s - a.t_s
    f = 0.0 if span <= 0 else (t_s - a.t_s) / span
    lin = {n: getattr(a, n) + f * (getattr(b, n) - getattr(a, n)) for n in _LINEAR}
    ang = {n: _lerp_angle_deg(getattr(a, n), getattr(b, n), f) for n in _ANGLES}
    return PoseSample(t_s=t_s, **lin, **ang)


def _moved(s: PoseSample, t_s: float) -> PoseSample:
    """``s`` carried to ``t_s`` at its own velocity, attitude held."""
    dt = t_s - s.t_s
    return PoseSample(
        t_s,
        s.north_m + s.vn_m_s * dt,
        s.east_m + s.ve_m_s * dt,
        s.down_m + s.vd_m_s * dt,
        s.vn_m_s,
        s.ve_m_s,
        s.vd_m_s,
        s.roll_deg,
        s.pitch_deg,
        s.yaw_deg,
    )


class PoseBuffer:
    """A ring buffer of :class:`PoseSample` in time order; see the module docstring."""

    def __init__(
        self, capacity: int = 200, max_extrapolation_s: float = 0.05, max_gap_s: float = 0.5
    ) -> None:
        """``capacity`` samples (200 at 50 Hz telemetry: 4 s, far more than any frame's age);
        ``max_extrapolation_s`` how far beyond the first or last sample ``at`` still answers;
        ``max_gap_s`` the widest gap between two samples it interpolates across."""
        if capacity < 2:
            raise ValueError(f"PoseBuffer.capacity: {capacity!r} must be >= 2")
        for name, v in (("max_extrapolation_s", max_extrapolation_s), ("max_gap_s", max_gap_s)):
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"PoseBuffer.{name}: {v!r} must be finite and >= 0")
        self.capacity = capacity
        self.max_extrapolation_s = max_extrapolation_s
        self.max_gap_s = max_gap_s
        self._samples: collections.deque[PoseSample] = collections.deque(maxlen=capacity)
        self._times: collections.deque[float] = collections.deque(maxlen=capacity)

    def __len__(self) -> int:
        return len(self._samples)

    def clear(self) -> None:
        self._samples.clear()
        self._times.clear()

    @property
    def newest(self) -> PoseSample | None:
        return self._samples[-1] if self._samples else None

    @property
    def oldest(self) -> PoseSample | None:
        return self._samples[0] if self._samples else None

    def add(self, sample: PoseSample) -> bool:
        """Append a sample; False (and ignored) when it is not newer than the newest one or has
        a non-finite value (MAVSDK fills missing fields with NaN). The oldest sample drops out
        when the buffer is full."""
        if not sample.is_finite():
            return False
        if self._times and sample.t_s <= self._times[-1]:
            return False
        self._samples.append(sample)
        self._times.append(sample.t_s)
        return True

    def at(self, t_s: float) -> PoseSample | None:
        """The state at ``t_s``, or None when the buffer cannot say (see the module docstring)."""
        if not self._samples or not math.isfinite(t_s):
            return None
        first, last = self._samples[0], self._samples[-1]
        if t_s >= last.t_s:
            return _moved(last, t_s) if t_s - last.t_s <= self.max_extrapolation_s else None
        if t_s < first.t_s:
            return _moved(first, t_s) if first.t_s - t_s <= self.max_extrapolation_s else None
        i = bisect.bisect_right(self._times, t_s)  # first.t_s <= t_s < last.t_s: 1 <= i < len
        a, b = self._samples[i - 1], self._samples[i]
        if b.t_s - a.t_s > self.max_gap_s:
            return None
        return interpolate(a, b, t_s)
