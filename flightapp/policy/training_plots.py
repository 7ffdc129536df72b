"""The paper's training figures: moving-average reward (Fig. 4) and speeds (Fig. 5) against steps,
and learned trajectories from the side and from above (Fig. 6). matplotlib only, no torch."""

from __future__ import annotations

import csv
import dataclasses
from pathlib import Path

import numpy as np

from flightapp.policy.actor import OnnxActor
from flightapp.policy.env import EnvConfig, LandingEnv, Placement


def moving_average(x: np.ndarray, window: int) -> np.ndarray:
    if len(x) == 0:
        return x
    w = max(1, min(window, len(x)))
    return np.convolve(x, np.ones(w) / w, mode="valid")


def _pyplot():  # type: ignore[no-untyped-def]
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_curves(episodes_csv: Path, out: Path, window: int = 20) -> Path:
    """Figs. 4-5: moving averages of episode reward, mean speed and success against environment
    steps, phase 2's start marked; ``out/training_curves.png``."""
    return plot_runs({"": episodes_csv}, out / "training_curves.png", window)


def curve(
    rows: list[dict[str, str]], key: str, window: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One run's ``key`` per episode against the environment step it ended at, and its moving
    average over ``window`` episodes (each point at the step of the window's last episode)."""
    steps = np.array([int(r["timestep"]) for r in rows])
    y = np.array([float(r[key]) for r in rows])
    ma = moving_average(y, window)
    return steps, y, steps[len(y) - len(ma) :], ma


def plot_runs(runs: dict[str, Path], path: Path, window: int = 20) -> Path:
    """:func:`plot_curves` for several runs on the same axes (an ablation), one colour per run
    (``runs``: label -> its ``episodes.csv``). The x axis is the environment step at which each
    episode ended (the CSV's ``timestep``), so runs whose episodes differ in length compare."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(15, 4))
    keys = (
        ("reward", "episode reward"),
        ("mean_speed_m_s", "mean horizontal speed (m/s)"),
        ("success", "success rate"),
    )
    for i, (label, csv_path) in enumerate(runs.items()):
        with csv_path.open() as f:
            rows = list(csv.DictReader(f))
        phase2 = None  # the step phase 2 began at, when the run had a phase 1
        if any(r["phase"] == "1" for r in rows):
            phase2 = next((int(r["timestep"]) for r in rows if r["phase"] == "2"), None)
        for ax, (key, _) in zip(axes, keys, strict=True):
            steps, y, ma_steps, ma = curve(rows, key, window)
            if len(runs) == 1:
                ax.plot(steps, y, alpha=0.25, color=f"C{i}")
            ax.plot(ma_steps, ma, color=f"C{i}", label=label or None)
            if phase2 is not None and len(runs) == 1:
                ax.axvline(phase2, color="k", ls="--", lw=0.8, label="phase 2")
    for ax, (_, label) in zip(axes, keys, strict=True):
        ax.set(xlabel="environment steps", ylabel=label)
        ax.set_title(f"{label} (moving average of {window} episodes)")
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend()
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def plot_trajectories(onnx_path: Path, env_cfg: EnvConfig, out: Path, n: int = 4) -> Path:
    """Fig. 6: side and top views of ``n`` landings of the actor (fast mode), boat-relative."""
    actor = OnnxActor.load(onnx_path)
    env = LandingEnv(dataclasses.replace(env_cfg, mode="fast", phase=2, max_steps=2000))
    plt = _pyplot()
    fig, (side, top) = plt.subplots(1, 2, figsize=(12, 5))
    rng = np.random.default_rng(123)
    for i in range(n):
        p = Placement(
            (float(rng.uniform(-4, 4)), float(rng.uniform(-4, 4))),
            float(rng.uniform(0, 2 * np.pi)),
            0.0,
            world_seed=i,
        )
        actor.reset()
        _, info = env.reset(seed=i, options={"placement": p})
        done = False
        while not done:
            v = actor.act(info["detection"], info["height_m"])
            _, _, term, trunc, info = env.step(env.action_for(v))
            done = term or trunc
        assert env.world is not None
        tr = env.world.track
        n_ = np.array([t.vehicle_ned_m[0] - t.boat_ne_m[0] for t in tr])
        e_ = np.array([t.vehicle_ned_m[1] - t.boat_ne_m[1] for t in tr])
        alt = np.array([-t.vehicle_ned_m[2] for t in tr])
        label = f"{info['outcome']} ({info['t_s']:.0f} s)"
        side.plot(np.hypot(n_, e_), alt, label=label)
        top.plot(e_, n_, label=label)
        top.plot(e_[0], n_[0], "o", color=f"C{i}")
    side.set(xlabel="horizontal distance to the deck centre (m)", ylabel="height (m)")
    side.set_title("side view")
    top.plot(0, 0, "ks", label="deck centre")
    top.set(xlabel="east of the boat (m)", ylabel="north of the boat (m)", title="top view")
    top.set_aspect("equal", adjustable="datalim")
    for ax in (side, top):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    path = out / "trajectories.png"
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def plot_training(episodes_csv: Path, onnx_path: Path, env_cfg: EnvConfig, out: Path) -> None:
    plot_curves(episodes_csv, out)
    plot_trajectories(onnx_path, env_cfg, out)
