"""A Kalman filter of the landing deck's horizontal position and velocity in local NED.

State ``x = [north_m, east_m, v_north_m_s, v_east_m_s]``; measurements are deck positions
(``DeckMeasurement``: north, east and their 2×2 covariance R, made from one detection at its
capture time). The model is constant velocity driven by white acceleration of power spectral
density ``q`` per axis (``FilterParams.accel_psd_m2_s3``), discretised exactly for any step::

    F = [[I, dt·I], [0, I]]
    Q = q · [[dt³/3 · I, dt²/2 · I], [dt²/2 · I, dt · I]]

so one prediction over 1 s equals twenty over 50 ms, and predicting through missed frames or
latency needs no fixed rate. Times are injected (any clock in seconds, the caller's).

- ``predict(t)`` is pure: the estimate at ``t`` from the state at its own time; the state is not
  moved, so a detection captured *before* ``t`` (latency) can still be applied at its capture
  time by ``update`` and then predicted to ``t`` again.
- ``update(m)``: the state is propagated to ``m.t_s`` (the capture time), then corrected. The
  innovation ``ν = z − H x`` and its covariance ``S = H P Hᵀ + R`` give the normalised
  innovation squared ``NIS = νᵀ S⁻¹ ν``; a measurement with NIS above ``gate_chi2`` (the
  chi-square quantile for 2 degrees of freedom, 13.82 = 99.9 %: one good measurement in 1000 is
  refused) is rejected and the state stays as predicted. After ``reinit_after`` rejections in a
  row the filter restarts from the newest measurement, so a wrong first fix (a false positive)
  or a jump it cannot follow cannot lock it out for good; unless the caller says the
  measurement may not restart it (``update(m, restart=False)``: the tracker's final approach,
  where the deck fills the view and what lies outside the gate is the detector's error). A lost
  estimate (below) starts a new track either way; with ``restart=False`` it keeps the lost
  track's velocity.
- Initialisation: from the first measurement, position covariance R, velocity 0 with variance
  ``init_velocity_sigma_m_s²`` per axis (large: the boat's speed is unknown), or the velocity
  given by ``velocity_prior`` (what an earlier track said; the mission's take-off watch) with
  its own variance, for the next initialisation only.
- ``lost``: the position's 1-sigma (square root of the larger eigenvalue of the 2×2 position
  covariance) is above ``lost_sigma_m``; the next measurement then starts a new track.
- A measurement older than the state (captured before the last one applied) is refused as
  ``STALE``: nothing is rolled back.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from flightapp.estimation.measurement import DeckMeasurement

FloatArray = NDArray[np.float64]

CHI2_2DOF_999 = 13.8155
"""Chi-square 2-dof quantile at 99.9 % (−2·ln(0.001))."""

H = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])


@dataclass(frozen=True)
class FilterParams:
    """Tuning of :class:`TargetFilter`; each value is documented in the module docstring."""

    accel_psd_m2_s3: float = 0.1
    """q: white-acceleration power spectral density per axis (m²/s³). Over T seconds it lets the
    velocity wander by sqrt(q·T): 0.32 m/s in 1 s. A boat turning at 2 m/s on a 20 m radius
    accelerates 0.2 m/s²; larger q follows manoeuvres sooner and passes more noise."""
    init_velocity_sigma_m_s: float = 2.0
    """1-sigma of the velocity at initialisation, per axis: boats up to ~4 m/s at 2 sigma.
    Wider lets the first two fixes, 0.1 s apart, set a velocity of metres per second from
    their noise alone; it also makes a young track lost sooner without measurements."""
    gate_chi2: float = CHI2_2DOF_999
    """Mahalanobis gate on the NIS (2 dof); ``math.inf`` accepts everything."""
    reinit_after: int = 5
    """Consecutive rejections after which the filter restarts from the newest measurement."""
    lost_sigma_m: float = 2.0
    """Position 1-sigma above which the estimate is lost (the deck is 2.6 × 2.0 m)."""
    max_stale_s: float = 1e-6
    """A measurement captured this much before the state's time is still applied (clock jitter)."""

    def __post_init__(self) -> None:
        for name in ("accel_psd_m2_s3", "init_velocity_sigma_m_s", "lost_sigma_m", "max_stale_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"FilterParams.{name}: {v!r} must be finite and >= 0")
        if not self.gate_chi2 > 0:
            raise ValueError(f"FilterParams.gate_chi2: {self.gate_chi2!r} must be > 0")
        if self.reinit_after < 1:
            raise ValueError(f"FilterParams.reinit_after: {self.reinit_after!r} must be >= 1")


class UpdateStatus(enum.StrEnum):
    INITIALISED = "initialised"
    """The first measurement, or the first after the estimate was lost."""
    ACCEPTED = "accepted"
    REJECTED = "rejected"
    """Outside the gate; the state is the prediction."""
    REINITIALISED = "reinitialised"
    """Outside the gate ``reinit_after`` times in a row: restarted from this measurement."""
    STALE = "stale"
    """Captured before the state's time; ignored."""


Matrix = tuple[tuple[float, ...], ...]


def _tup(a: FloatArray) -> Matrix:
    return tuple(tuple(float(v) for v in row) for row in a)


@dataclass(frozen=True)
class TargetEstimate:
    """The filter's belief at ``t_s``, frozen for logs and for the controller."""

    t_s: float
    north_m: float
    east_m: float
    vn_m_s: float
    ve_m_s: float
    covariance: Matrix
    """4×4 over (north, east, v_north, v_east), m and m/s."""
    age_s: float
    """Time since the last measurement that was applied (accepted or (re)initialised)."""
    innovation_ne_m: tuple[float, float] | None
    """Innovation of the last gated measurement (accepted or rejected), m; None before any."""
    nis: float | None
    """Its normalised innovation squared."""
    rejections: int
    """Consecutive rejections so far."""
    lost: bool

    @property
    def position(self) -> FloatArray:
        return np.array([self.north_m, self.east_m])

    @property
    def velocity(self) -> FloatArray:
        return np.array([self.vn_m_s, self.ve_m_s])

    @property
    def cov(self) -> FloatArray:
        return np.array(self.covariance, dtype=np.float64)

    @property
    def position_sigma_m(self) -> float:
        return _sigma(self.cov[:2, :2])

    @property
    def velocity_sigma_m_s(self) -> float:
        return _sigma(self.cov[2:, 2:])

    def as_dict(self) -> dict[str, Any]:
        """A flat record for the flight log (rounded)."""
        return {
            "t": round(self.t_s, 4),
            "ne": [round(self.north_m, 3), round(self.east_m, 3)],
            "v_ne": [round(self.vn_m_s, 3), round(self.ve_m_s, 3)],
            "sigma_m": round(self.position_sigma_m, 3),
            "sigma_v": round(self.velocity_sigma_m_s, 3),
            "age_s": round(self.age_s, 3),
            "innov": None
            if self.innovation_ne_m is None
            else [round(v, 3) for v in self.innovation_ne_m],
            "nis": None if self.nis is None else round(self.nis, 2),
            "rej": self.rejections,
            "lost": self.lost,
        }


@dataclass(frozen=True)
class UpdateResult:
    status: UpdateStatus
    nis: float | None
    """None when no gate was applied (initialisation, stale)."""
    innovation_ne_m: tuple[float, float] | None

    @property
    def applied(self) -> bool:
        return self.status in (
            UpdateStatus.INITIALISED,
            UpdateStatus.ACCEPTED,
            UpdateStatus.REINITIALISED,
        )


def _sigma(cov2: FloatArray) -> float:
    return float(math.sqrt(max(0.0, float(np.linalg.eigvalsh(cov2)[-1]))))


def transition(
    dt_s: float, q: float, turn_rate_rad_s: float = 0.0
) -> tuple[FloatArray, FloatArray]:
    """F and Q of the constant-velocity model over ``dt_s`` (see the module docstring); with a
    turn rate ω ≠ 0, F is the coordinated turn's (the velocity turns at ω, positive from north
    towards east, its speed kept; the position follows the arc) and Q stays the straight
    model's."""
    f = np.eye(4)  # built element by element: np.block was a tenth of a training step
    f[0, 2] = f[1, 3] = dt_s
    w = turn_rate_rad_s
    if w != 0.0:
        sn, cs = math.sin(w * dt_s), math.cos(w * dt_s)
        a, b = sn / w, (1.0 - cs) / w
        f[0, 2], f[0, 3], f[1, 2], f[1, 3] = a, -b, b, a
        f[2:, 2:] = [[cs, -sn], [sn, cs]]
    qm = np.zeros((4, 4))
    qm[0, 0] = qm[1, 1] = q * (dt_s**3 / 3)
    qm[0, 2] = qm[2, 0] = qm[1, 3] = qm[3, 1] = q * (dt_s**2 / 2)
    qm[2, 2] = qm[3, 3] = q * dt_s
    return f, qm


class TargetFilter:
    """See the module docstring. One instance per flight (``reset`` between attempts)."""

    def __init__(self, params: FilterParams | None = None) -> None:
        self.params = params or FilterParams()
        self.reset()

    def reset(self) -> None:
        self.x: FloatArray = np.zeros(4)
        self.p: FloatArray = np.eye(4)
        self.t_s = math.nan
        """Time of the state."""
        self.last_applied_s = math.nan
        self.rejections = 0
        self.last_innovation: tuple[float, float] | None = None
        self.last_nis: float | None = None
        self.initialised = False
        self._velocity_prior: tuple[float, float, float] | None = None
        self.turn_rate_rad_s = 0.0
        """The turn rate every prediction assumes (``transition``); 0: straight. The caller's
        (the tracker's, near the deck); a reset sets it back to 0."""

    def velocity_prior(self, vn_m_s: float, ve_m_s: float, sigma_m_s: float) -> None:
        """The next initialisation starts at this velocity (1-sigma ``sigma_m_s`` per axis)
        instead of at rest; a later one starts at rest again."""
        vals = (vn_m_s, ve_m_s, sigma_m_s)
        if not (all(math.isfinite(v) for v in vals) and sigma_m_s > 0):
            raise ValueError(f"velocity prior {vals}: must be finite, sigma > 0")
        self._velocity_prior = vals

    # -- prediction ----------------------------------------------------------------------------
    def _propagate(self, t_s: float) -> tuple[FloatArray, FloatArray]:
        dt = t_s - self.t_s
        f, q = transition(dt, self.params.accel_psd_m2_s3, self.turn_rate_rad_s)
        if dt < 0:  # backwards (a caller's clock behind the state): move the mean only
            return f @ self.x, self.p.copy()
        return f @ self.x, f @ self.p @ f.T + q

    def _lost(self, p: FloatArray) -> bool:
        return _sigma(p[:2, :2]) > self.params.lost_sigma_m

    def predict(self, t_s: float) -> TargetEstimate | None:
        """The estimate at ``t_s`` (None before the first measurement); the state is unchanged."""
        if not self.initialised:
            return None
        x, p = self._propagate(t_s)
        return self._estimate(t_s, x, p)

    def _estimate(self, t_s: float, x: FloatArray, p: FloatArray) -> TargetEstimate:
        return TargetEstimate(
            t_s=t_s,
            north_m=float(x[0]),
            east_m=float(x[1]),
            vn_m_s=float(x[2]),
            ve_m_s=float(x[3]),
            covariance=_tup(p),
            age_s=t_s - self.last_applied_s,
            innovation_ne_m=self.last_innovation,
            nis=self.last_nis,
            rejections=self.rejections,
            lost=self._lost(p),
        )

    def lost(self, t_s: float) -> bool:
        """Whether the estimate at ``t_s`` is lost (True before the first measurement)."""
        est = self.predict(t_s)
        return est is None or est.lost

    # -- correction ----------------------------------------------------------------------------
    def _initialise(self, m: DeckMeasurement) -> None:
        vn, ve, sigma = self._velocity_prior or (0.0, 0.0, self.params.init_velocity_sigma_m_s)
        self._velocity_prior = None
        s2 = sigma**2
        self.x = np.array([m.north_m, m.east_m, vn, ve])
        self.p = np.zeros((4, 4))
        self.p[:2, :2] = m.covariance
        self.p[2:, 2:] = s2 * np.eye(2)
        self.t_s = self.last_applied_s = m.t_s
        self.rejections = 0
        self.initialised = True

    def update(
        self,
        m: DeckMeasurement,
        restart: bool = True,
        velocity_gain: float = 1.0,
        along_track_gain: float | None = None,
        along_track_min_speed_m_s: float = 0.0,
    ) -> UpdateResult:
        """Apply one measurement at its capture time ``m.t_s``; see the module docstring.
        ``restart=False``: a rejection never restarts the filter from ``m``, however many came
        before it (they go on being counted); an estimate that has become lost still starts a
        new track at ``m`` (its position is unknown by then), but at the lost track's predicted
        velocity and velocity sigma, not at rest. ``velocity_gain`` (0..1) scales the Kalman
        gain's velocity rows: 0 corrects the position only and leaves the velocity as
        predicted (a Schmidt, "consider" update); the covariance is updated for the gain used
        (Joseph form), so it stays consistent. ``along_track_gain`` (0..1, None: not used):
        ``velocity_gain`` then scales only the correction across the predicted velocity, and
        this one the correction along it (a deck that speeds up or slows down is learned at
        this share while its sideways wander is learned at the other), when the predicted
        speed is at least ``along_track_min_speed_m_s``; slower, ``velocity_gain`` both ways."""
        for name, gain in (
            ("velocity_gain", velocity_gain),
            ("along_track_gain", along_track_gain),
        ):
            if gain is not None and not 0.0 <= gain <= 1.0:  # NaN too
                raise ValueError(f"{name} {gain!r}: must be in [0, 1]")
        if not self.initialised:
            self._initialise(m)
            return UpdateResult(UpdateStatus.INITIALISED, None, None)
        if m.t_s < self.t_s - self.params.max_stale_s:
            return UpdateResult(UpdateStatus.STALE, None, None)
        t = max(m.t_s, self.t_s)
        x, p = self._propagate(t)
        if self._lost(p):
            if not restart and self._velocity_prior is None:  # the position is gone, but the
                sigma_v = max(_sigma(p[2:, 2:]), 1e-3)  # track's velocity still holds
                self._velocity_prior = (float(x[2]), float(x[3]), sigma_v)
            self._initialise(m)
            return UpdateResult(UpdateStatus.INITIALISED, None, None)
        r = m.covariance
        nu = m.position - H @ x
        s = H @ p @ H.T + r
        nis = float(nu @ np.linalg.solve(s, nu))
        innovation = (float(nu[0]), float(nu[1]))
        self.last_innovation, self.last_nis = innovation, nis
        if not nis <= self.params.gate_chi2:  # NaN is rejected too
            self.rejections += 1
            if restart and self.rejections >= self.params.reinit_after:
                self._initialise(m)
                return UpdateResult(UpdateStatus.REINITIALISED, nis, innovation)
            self.x, self.p, self.t_s = x, p, t
            return UpdateResult(UpdateStatus.REJECTED, nis, innovation)
        k = p @ H.T @ np.linalg.inv(s)
        speed = float(np.hypot(x[2], x[3]))
        if along_track_gain is not None and speed > max(along_track_min_speed_m_s, 1e-6):
            # cross-track scaled by velocity_gain, along-track by along_track_gain
            u = x[2:] / speed
            along, cross = np.outer(u, u), np.eye(2) - np.outer(u, u)
            k[2:, :] = (along_track_gain * along + velocity_gain * cross) @ k[2:, :]
        elif velocity_gain != 1.0:
            k[2:, :] *= velocity_gain
        i_kh = np.eye(4) - k @ H
        self.x = x + k @ nu
        self.p = i_kh @ p @ i_kh.T + k @ r @ k.T  # Joseph form: stays symmetric and positive
        self.p = 0.5 * (self.p + self.p.T)
        self.t_s = self.last_applied_s = t
        self.rejections = 0
        return UpdateResult(UpdateStatus.ACCEPTED, nis, innovation)
