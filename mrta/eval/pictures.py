"""Pictures of evaluation episodes and training runs (matplotlib figures drawn without pyplot,
so importing this leaves the process's matplotlib backend alone; GIFs with Pillow)."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Polygon
from PIL import Image

from mrta.envs.render import robot_colour
from mrta.eval.metrics import EpisodeLog


def _figure(width: float, height: float):
    """A figure and its axes, rendered by savefig's Agg canvas (no pyplot state to close)."""
    fig = Figure(figsize=(width, height))
    return fig, fig.subplots()


def _rgb(r: int) -> tuple[float, float, float]:
    return tuple(c / 255 for c in robot_colour(r))


def plot_trajectories(ep: EpisodeLog, layout: dict, path: Path, *, title: str = "") -> Path:
    """One episode: obstacles at its start, goals, each robot's path in its own colour, and the
    moving obstacles' paths dotted where they were recorded."""
    fig, ax = _figure(5, 5)
    side = float(layout["arena_size"])
    ax.add_patch(Polygon([(0, 0), (side, 0), (side, side), (0, side)], closed=True, fill=False, lw=2))
    for p, r, a in zip(layout["circ_pos"], layout["circ_r"], layout["circ_active"], strict=True):
        if a:
            ax.add_patch(Circle(p, r, color="0.4"))
    for p, h, yaw, a in zip(layout["box_pos"], layout["box_half"], layout["box_yaw"], layout["box_active"], strict=True):
        if a:
            c, s = math.cos(yaw), math.sin(yaw)
            corners = [(p[0] + c * x - s * y, p[1] + s * x + c * y) for x, y in ((h[0], h[1]), (-h[0], h[1]), (-h[0], -h[1]), (h[0], -h[1]))]
            ax.add_patch(Polygon(corners, closed=True, color="0.4"))
    for p, r, a in zip(layout["mov_pos"], layout["mov_r"], layout["mov_active"], strict=True):
        if a:
            ax.add_patch(Circle(p, r, color=(0.63, 0.24, 0.63), alpha=0.5))
    if ep.mover_positions is not None:  # each moving obstacle's path, dotted
        for m in range(ep.mover_positions.shape[1]):
            ax.plot(ep.mover_positions[:, m, 0], ep.mover_positions[:, m, 1], ":", color=(0.63, 0.24, 0.63), lw=1)
    for g, p in enumerate(ep.goals):
        owner = np.nonzero(ep.claimed_goal == g)[0]
        colour = _rgb(int(owner[0])) if owner.size else (0.8, 0.67, 0.0)
        ax.add_patch(Circle(p, ep.tolerance, fill=False, color=colour, lw=2))
        ax.plot(*p, marker="x", color=colour)
    for r in range(ep.positions.shape[1]):
        xy = ep.positions[:, r]
        ax.plot(xy[:, 0], xy[:, 1], color=_rgb(r), lw=1.5, label=f"robot {r}")
        ax.plot(*xy[0], marker="o", color=_rgb(r))
    outcome = "success" if ep.success else "collision" if ep.collision else "timeout" if ep.timeout else "ended"
    ax.set_title(title or f"{outcome}, {ep.duration:.1f} s")
    ax.set_xlim(-0.1, side + 0.1)
    ax.set_ylim(-0.1, side + 0.1)
    ax.set_aspect("equal")
    ax.legend(loc="upper right", fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    return path


def write_gif(frames: list[np.ndarray], path: Path, *, seconds_per_frame: float) -> Path:
    """An animated GIF, one frame per control step (played at simulated speed)."""
    if not frames:
        raise ValueError("no frames to write")
    images = [Image.fromarray(f) for f in frames]
    images[0].save(path, save_all=True, append_images=images[1:], duration=max(20, int(1000 * seconds_per_frame)), loop=0)
    return path


# -- training runs -----------------------------------------------------------------------------
def read_scalar(run: Path, name: str) -> tuple[np.ndarray, np.ndarray]:
    """``(frames, values)`` of one scalar logged by torchrl's CSVLogger under ``run/logs/scalars``."""
    path = run / "logs" / "scalars" / f"{name}.csv"
    steps, values = [], []
    with open(path) as f:
        for row in csv.reader(f):
            if len(row) == 2:
                steps.append(float(row[0]))
                values.append(float(row[1]))
    return np.array(steps), np.array(values)


def _smooth(y: np.ndarray, k: int = 10) -> np.ndarray:
    if y.size < k:
        return y
    return np.convolve(y, np.ones(k) / k, mode="valid")


def plot_run(run: Path, out: Path) -> list[Path]:
    """The paper's Fig. 4/5 (mean episode reward per robot against frames), success rate with
    curriculum stage boundaries, and the reward-term breakdown, from a run's CSV logs."""
    scalars = run / "logs" / "scalars"
    if not scalars.is_dir():
        raise FileNotFoundError(f"{scalars} does not exist: is {run} a run directory with csv logs?")
    out.mkdir(parents=True, exist_ok=True)
    written = []
    boundaries = []
    if (scalars / "curriculum" / "stage.csv").is_file():
        f, s = read_scalar(run, "curriculum/stage")
        boundaries = [(f[i], int(s[i])) for i in range(1, len(s)) if s[i] != s[i - 1]]

    def save(ax, fig, name: str, ylabel: str) -> None:
        """Common finish of every curve: labels, legend, stage boundaries, file."""
        ax.set_xlabel("environment steps")
        ax.set_ylabel(ylabel)
        ax.legend(fontsize=8)
        for x, stage in boundaries:
            ax.axvline(x, color="0.6", ls="--", lw=1)
            ax.text(x, ax.get_ylim()[1], f" stage {stage}", fontsize=7, va="top")
        fig.tight_layout()
        written.append(out / name)
        fig.savefig(written[-1], dpi=100)

    def smoothed(name: str) -> tuple[np.ndarray, np.ndarray]:
        f, y = read_scalar(run, name)
        ys = _smooth(y)
        return f[len(f) - len(ys):], ys

    robots = sorted((scalars / "train" / "episode_reward").glob("robot_*.csv"))
    if robots:
        fig, ax = _figure(7, 4)
        for p in robots:
            r = int(p.stem.split("_")[1])
            ax.plot(*smoothed(f"train/episode_reward/{p.stem}"), color=_rgb(r), label=f"robot {r}")
        save(ax, fig, "episode_reward.png", "mean episode reward")
    if (scalars / "train" / "success_rate.csv").is_file():
        fig, ax = _figure(7, 4)
        ax.plot(*read_scalar(run, "train/success_rate"), color="0.8", lw=0.8, label="per batch")
        ax.plot(*smoothed("train/success_rate"), color="C0", label="10-batch mean")
        ax.set_ylim(0, 1.02)
        save(ax, fig, "success_rate.png", "success rate (training episodes)")
    terms = sorted((scalars / "train" / "reward_terms").glob("*.csv"))
    if terms:
        fig, ax = _figure(7, 4)
        for p in terms:
            ax.plot(*smoothed(f"train/reward_terms/{p.stem}"), label=p.stem)
        save(ax, fig, "reward_terms.png", "mean per acting agent-step")
    if not written:
        raise FileNotFoundError(f"no training scalars under {scalars}")
    return written
