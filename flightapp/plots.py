"""Flight plots: trajectory from above and from the side (like the paper's Fig. 6) and the boat's
pixel offset over time. matplotlib is imported only here and only when a plot is asked for."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any


def plot_flight(
    track: Sequence[dict[str, Any]],
    pixel_error: Sequence[tuple[float, float]],
    out_path: Path,
    title: str = "",
) -> Path:
    """Write a PNG with three panels.

    ``track``: points with ``t_s``, ``vehicle_ned_m`` (n, e, d) and, where known (ground truth in
    simulation), ``boat_ne_m``.
    ``pixel_error``: (t_s, distance of the boat from the image centre in pixels).
    """
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as e:  # pragma: no cover - depends on the install
        raise RuntimeError("plots need matplotlib: pip install 'flightapp[dev]'") from e

    t = [p["t_s"] for p in track]
    vn = [p["vehicle_ned_m"][0] for p in track]
    ve = [p["vehicle_ned_m"][1] for p in track]
    alt = [-p["vehicle_ned_m"][2] for p in track]
    bn = [p["boat_ne_m"][0] for p in track if p.get("boat_ne_m")]
    be = [p["boat_ne_m"][1] for p in track if p.get("boat_ne_m")]

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.6))
    top, side, err = axes
    top.plot(ve, vn, label="vehicle")
    if bn:
        top.plot(be, bn, "--", label="boat")
        top.plot(be[-1], bn[-1], "s", color="C1")
    if track:
        top.plot(ve[0], vn[0], "o", color="C0")
        top.plot(ve[-1], vn[-1], "x", color="C0", markersize=10)
    top.set(xlabel="east (m)", ylabel="north (m)", title="top view")
    top.set_aspect("equal", adjustable="datalim")
    top.legend()
    side.plot(t, alt)
    side.set(xlabel="time (s)", ylabel="height above mean water (m)", title="side view")
    if pixel_error:
        et, ed = zip(*pixel_error, strict=True)
        err.plot(et, ed)
    err.set(xlabel="time (s)", ylabel="boat offset from image centre (px)", title="pixel error")
    for ax in axes:
        ax.grid(alpha=0.3)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    out_path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_path, dpi=90)
    plt.close(fig)
    return out_path


def plot_flight_log(directory: Path) -> Path:
    """``flight.png`` from a flight directory's ``ticks.jsonl`` (what the app itself saw)."""
    from flightapp.flightlog import read_jsonl

    ticks = read_jsonl(directory / "ticks.jsonl")
    track = [{"t_s": t["t"], "vehicle_ned_m": t["ned"]} for t in ticks if t.get("ned")]
    errors = [
        (t["t"], float((t["det"][0] ** 2 + t["det"][1] ** 2) ** 0.5))
        for t in ticks
        if t.get("det") and t.get("det_age_s") is not None and t["det_age_s"] < 0.5
    ]
    return plot_flight(track, errors, directory / "flight.png", title=directory.name)
