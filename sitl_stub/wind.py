"""Wind: a mean vector plus gusts (a seeded Ornstein-Uhlenbeck process per axis) plus scheduled
gust events from fault injection. Velocities are the air's motion in NED (m/s)."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class WindParams:
    speed_m_s: float = 0.0
    from_deg: float = 0.0
    """Meteorological convention: where the wind blows *from*, degrees clockwise from north."""
    gust_sigma_m_s: float = 0.0
    """Standard deviation of the gust component on each horizontal axis."""
    gust_tau_s: float = 4.0


@dataclass(frozen=True)
class WindState:
    gust_m_s: FloatArray
    """The random gust component, shape (..., 3) (the vertical component stays 0)."""
    event_m_s: FloatArray
    """An injected gust (fault injection), added on top; it decays with ``gust_tau_s``."""


def mean_wind(params: WindParams) -> FloatArray:
    to_rad = np.deg2rad(params.from_deg + 180.0)
    return np.array([params.speed_m_s * np.cos(to_rad), params.speed_m_s * np.sin(to_rad), 0.0])


def initial_wind() -> WindState:
    return WindState(np.zeros(3), np.zeros(3))


def step_wind(
    params: WindParams, state: WindState, dt_s: float, rng: np.random.Generator
) -> WindState:
    a = min(1.0, dt_s / params.gust_tau_s)
    noise = rng.normal(size=3) * np.array([1.0, 1.0, 0.0])
    gust = state.gust_m_s - a * state.gust_m_s + params.gust_sigma_m_s * np.sqrt(2 * a) * noise
    return WindState(gust, state.event_m_s * (1.0 - a))


def wind_velocity(params: WindParams, state: WindState) -> FloatArray:
    return mean_wind(params) + state.gust_m_s + state.event_m_s


def inject_gust(state: WindState, north_m_s: float, east_m_s: float) -> WindState:
    return replace(state, event_m_s=state.event_m_s + np.array([north_m_s, east_m_s, 0.0]))
