"""Evaluation metrics over recorded episodes: the paper's Tables 2/3 and the allocation quality.

Everything here works on ``EpisodeLog`` records (numpy arrays of one finished episode, robots
in the episode only), so each metric can be checked on hand-built episodes with known answers.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment


@dataclass
class EpisodeLog:
    """One finished evaluation episode; ``R``: its robots, ``G``: its goals, ``T``: its steps."""

    success: bool
    """The episode was won (``mrta.envs.rules.Ending.success``: the arena's goals claimed by
    distinct robots before T_max, no collision ended it)."""
    collision: bool
    """Some robot collided."""
    timeout: bool
    """Truncated at T_max."""
    duration: float
    """Simulated seconds."""
    control_period: float
    """Seconds per step."""
    positions: np.ndarray
    """``[T + 1, R, 2]`` robot positions, the start included."""
    commands: np.ndarray
    """``[T, R, 2]`` applied (linear, angular) velocity per step."""
    acting: np.ndarray
    """``[T, R]`` whether the robot was driving during the step."""
    goals: np.ndarray
    """``[G, 2]`` goal positions."""
    claimed_goal: np.ndarray
    """``[R]`` index of the goal each robot claimed, -1 for none."""
    arrival_time: np.ndarray
    """``[R]`` seconds until the robot claimed its goal, NaN if it did not."""
    collision_time: np.ndarray
    """``[R]`` seconds until the robot's first collision, NaN if none."""
    collision_cause: np.ndarray | None = None
    """``[R]`` what each robot's first collision touched, a code into ``CONTACT_CAUSES`` (0: none)."""
    collision_struck: np.ndarray | None = None
    """``[R]`` whether that robot was struck (standing or moving away) rather than driving into it."""
    occupied_events: int = 0
    """Times a robot arrived at a goal another robot already held (paper eq. 3's 0 case)."""
    tolerance: float = 0.25
    """Goal tolerance: a robot needs to cover only ``distance - tolerance``."""
    arena: int = 0
    """Which arena of the batch ran it."""
    index: int = 0
    """The episode's index in its evaluation (the same episode under every policy, same seed)."""
    layout_seed: int | None = None
    """The generator seed its layout was spawned from."""
    layout: dict | None = None
    """Obstacles and arena size at the start (numpy arrays), for pictures."""
    headings: np.ndarray | None = None
    """``[T + 1, R]`` robot headings (rad), the start included."""
    mover_positions: np.ndarray | None = None
    """``[T + 1, M, 2]`` centres of the episode's moving obstacles, the start included."""


def bootstrap_ci(values: np.ndarray, *, level: float = 0.95, resamples: int = 2000, seed: int = 0,
                 rng: np.random.Generator | None = None) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean of ``values``, resampled with ``rng`` (a stream
    the caller goes on drawing from) or a new generator seeded with ``seed``."""
    values = np.asarray(values, dtype=float)
    if values.size == 0:
        return (float("nan"), float("nan"))
    rng = np.random.default_rng(seed) if rng is None else rng
    means = values[rng.integers(0, values.size, size=(resamples, values.size))].mean(axis=1)
    lo, hi = np.quantile(means, [(1 - level) / 2, 1 - (1 - level) / 2])
    return float(lo), float(hi)


def makespan(ep: EpisodeLog) -> float:
    """The paper's objective (eq. 2): the last robot's arrival time; NaN unless the episode succeeded."""
    return float(np.nanmax(ep.arrival_time)) if ep.success else float("nan")


def allocation_optimality(ep: EpisodeLog) -> float:
    """Summed start-to-goal distance of the assignment the robots made over the Hungarian
    optimum on the same start positions (1 is optimal); NaN unless every robot claimed a goal."""
    if not ep.success or (ep.claimed_goal < 0).any():
        return float("nan")
    start = ep.positions[0]
    cost = np.linalg.norm(start[:, None, :] - ep.goals[None, :, :], axis=-1)  # [R, G]
    rows, cols = linear_sum_assignment(cost)
    best = cost[rows, cols].sum()
    made = cost[np.arange(len(start)), ep.claimed_goal].sum()
    return float(made / best) if best > 0 else 1.0


def path_lengths(ep: EpisodeLog) -> np.ndarray:
    """``[R]`` metres driven by each robot."""
    return np.linalg.norm(np.diff(ep.positions, axis=0), axis=-1).sum(axis=0)


def path_efficiency(ep: EpisodeLog) -> np.ndarray:
    """``[k]`` for each robot that claimed a goal: the shortest possible drive (straight line
    minus the goal tolerance) over the distance it drove, in (0, 1]."""
    got = ep.claimed_goal >= 0
    if not got.any():
        return np.zeros(0)
    need = np.linalg.norm(ep.positions[0, got] - ep.goals[ep.claimed_goal[got]], axis=-1) - ep.tolerance
    driven = path_lengths(ep)[got]
    return np.clip(np.maximum(need, 0.0) / np.maximum(driven, 1e-9), 0.0, 1.0)


STALL_SECONDS = 10.0
"""A timed-out episode is ``stalled`` when no robot still driving at the end covered
``STALL_METRES`` in its last ``STALL_SECONDS``: the missing goals would never be claimed."""
STALL_METRES = 0.25


def timeout_kind(ep: EpisodeLog) -> str | None:
    """``"stalled"`` or ``"still_driving"`` for a timed-out episode (see ``STALL_SECONDS``), else None."""
    if not ep.timeout:
        return None
    steps = max(1, int(round(STALL_SECONDS / ep.control_period)))
    driving = ep.acting[-1]
    if not driving.any():
        return "stalled"
    recent = ep.positions[-steps - 1:, driving]
    moved = np.linalg.norm(np.diff(recent, axis=0), axis=-1).sum(axis=0)
    return "still_driving" if bool((moved >= STALL_METRES).any()) else "stalled"


def collision_breakdown(episodes: list[EpisodeLog]) -> dict[str, dict[str, int]]:
    """Robots' first collisions counted by what they touched (``CONTACT_CAUSES``) and whether the
    robot drove into it (``driving_into``) or was hit standing or moving away (``struck``)."""
    from mrta.envs.physics import CONTACT_CAUSES

    out = {name: {"driving_into": 0, "struck": 0} for name in CONTACT_CAUSES[1:]}
    for ep in episodes:
        if ep.collision_cause is None:
            continue
        for code, struck in zip(ep.collision_cause, ep.collision_struck, strict=True):
            if code > 0:
                out[CONTACT_CAUSES[code]]["struck" if struck else "driving_into"] += 1
    return out


MOVER_BEARINGS = ("front", "side", "back")
"""Where a moving obstacle that a robot collided with was, seen from the robot: within 45 degrees
of its heading, 45 to 135 degrees off it, or behind."""


def mover_strike_bearings(episodes: list[EpisodeLog]) -> dict[str, int]:
    """Robots' first collisions with a moving obstacle, counted by the bearing of the nearest
    moving obstacle in the robot's frame at that step (``MOVER_BEARINGS``); episodes recorded
    without headings or mover paths are skipped."""
    from mrta.envs.physics import CONTACT_CAUSES

    mover = CONTACT_CAUSES.index("moving_obstacle")
    out = dict.fromkeys(MOVER_BEARINGS, 0)
    for ep in episodes:
        if ep.collision_cause is None or ep.headings is None or ep.mover_positions is None or not ep.mover_positions.shape[1]:
            continue
        for r in np.nonzero(ep.collision_cause == mover)[0]:
            t = int(round(ep.collision_time[r] / ep.control_period))
            rel = ep.mover_positions[t] - ep.positions[t, r]
            k = int(np.linalg.norm(rel, axis=-1).argmin())
            off = abs(np.angle(np.exp(1j * (np.arctan2(rel[k, 1], rel[k, 0]) - ep.headings[t, r]))))
            out[MOVER_BEARINGS[0 if off < np.pi / 4 else 1 if off <= 3 * np.pi / 4 else 2]] += 1
    return out


def driving_direction(episodes: list[EpisodeLog]) -> tuple[float | None, float | None]:
    """Mean applied linear velocity over the robots' moving steps (m/s) and the fraction of
    those steps driven backwards; a moving step: a driving robot with a linear or angular
    command above 1e-3."""
    v = [ep.commands[..., 0][ep.acting & (np.abs(ep.commands).max(-1) > 1e-3)] for ep in episodes]
    v = np.concatenate(v) if v else np.zeros(0)
    if v.size == 0:
        return None, None
    return float(v.mean()), float((v < -1e-3).mean())


def _mean_std(x: np.ndarray) -> tuple[float | None, float | None]:
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    return (float(x.mean()), float(x.std())) if x.size else (None, None)


def per_robot(episodes: list[EpisodeLog], *, wall_seconds: float | None = None) -> list[dict]:
    """The paper's Table 2/3 columns for each robot slot that took part in some episode."""
    slots = max((ep.positions.shape[1] for ep in episodes), default=0)
    out = []
    for r in range(slots):
        eps = [ep for ep in episodes if ep.positions.shape[1] > r]
        act = [ep.acting[:, r] for ep in eps]
        lin = np.concatenate([ep.commands[:, r, 0][a] for ep, a in zip(eps, act, strict=True)]) if eps else np.zeros(0)
        ang = np.concatenate([ep.commands[:, r, 1][a] for ep, a in zip(eps, act, strict=True)]) if eps else np.zeros(0)
        commands = int(sum(a.sum() for a in act))
        col = np.array([ep.collision_time[r] for ep in eps])
        arr = np.array([ep.arrival_time[r] for ep in eps])
        row = {
            "robot": r,
            "episodes": len(eps),
            "commands": commands,
            "control_hz": commands / wall_seconds if wall_seconds else None,
            "linear_velocity_mean": _mean_std(lin)[0],
            "linear_velocity_std": _mean_std(lin)[1],
            "angular_velocity_mean": _mean_std(ang)[0],
            "angular_velocity_std": _mean_std(ang)[1],
            "collisions": int(np.isfinite(col).sum()),
            "collision_time_mean": _mean_std(col)[0],
            "collision_time_std": _mean_std(col)[1],
            "goals_reached": int(np.isfinite(arr).sum()),
            "goal_time_mean": _mean_std(arr)[0],
            "goal_time_std": _mean_std(arr)[1],
        }
        out.append(row)
    return out


def episode_record(ep: EpisodeLog) -> dict:
    """One line of ``episodes.jsonl``: what two policies' runs of the same episode are compared on."""
    from mrta.envs.physics import CONTACT_CAUSES

    finite = lambda x: [None if not np.isfinite(t) else float(t) for t in x]  # noqa: E731
    causes = ep.collision_cause if ep.collision_cause is not None else np.zeros(len(ep.claimed_goal), dtype=int)
    struck = ep.collision_struck if ep.collision_struck is not None else np.zeros(len(causes), dtype=bool)
    span = makespan(ep)
    return {
        "index": ep.index,
        "layout_seed": ep.layout_seed,
        "arena": ep.arena,
        "success": ep.success,
        "collision": ep.collision,
        "timeout": ep.timeout,
        "timeout_kind": timeout_kind(ep),
        "duration": ep.duration,
        "makespan": None if np.isnan(span) else span,
        "goals_claimed": int((ep.claimed_goal >= 0).sum()),
        "goals": len(ep.goals),
        "claimed_goal": [int(g) for g in ep.claimed_goal],
        "arrival_time": finite(ep.arrival_time),
        "collision_time": finite(ep.collision_time),
        "collision_cause": [CONTACT_CAUSES[int(c)] if c > 0 else None for c in causes],
        "collision_struck": [bool(s) if c > 0 else None for c, s in zip(causes, struck, strict=True)],
        "duplicate_goal_events": ep.occupied_events,
    }


def summarize(episodes: list[EpisodeLog], *, wall_seconds: float | None = None, seed: int = 0) -> dict:
    """The report's numbers for a list of episodes (``wall_seconds``: time the harness ran)."""
    # imported here: the paired comparison (mrta.eval.compare) reads this module without torch
    import torch

    from mrta.envs.rules import goal_fraction

    if not episodes:
        raise ValueError("no episodes to summarize")
    success = np.array([ep.success for ep in episodes], dtype=float)
    spans = np.array([makespan(ep) for ep in episodes])
    alloc = np.array([allocation_optimality(ep) for ep in episodes])
    eff = np.concatenate([path_efficiency(ep) for ep in episodes])
    lo, hi = bootstrap_ci(success, seed=seed)
    kinds = [timeout_kind(ep) for ep in episodes]
    v_mean, reverse = driving_direction(episodes)
    return {
        "episodes": len(episodes),
        "success_rate": float(success.mean()),
        "success_rate_ci95": [lo, hi],
        "collision_rate": float(np.mean([ep.collision for ep in episodes])),
        "timeout_rate": float(np.mean([ep.timeout for ep in episodes])),
        "timeout_stalled_rate": float(np.mean([k == "stalled" for k in kinds])),
        "timeout_driving_rate": float(np.mean([k == "still_driving" for k in kinds])),
        "collisions_by_cause": collision_breakdown(episodes),
        "mover_strikes_by_bearing": mover_strike_bearings(episodes),
        "goal_rate": float(np.mean([float(goal_fraction(torch.as_tensor(ep.claimed_goal), torch.tensor(len(ep.goals))))
                                    for ep in episodes])),
        "makespan_mean": _mean_std(spans)[0],
        "makespan_std": _mean_std(spans)[1],
        "makespan_ci95": list(bootstrap_ci(spans[np.isfinite(spans)], seed=seed)),
        "allocation_optimality": _mean_std(alloc)[0],
        "duplicate_goal_events": int(sum(ep.occupied_events for ep in episodes)),
        "path_efficiency": float(eff.mean()) if eff.size else None,
        "mean_episode_seconds": float(np.mean([ep.duration for ep in episodes])),
        "linear_velocity_mean": v_mean,
        "reverse_fraction": reverse,
        "per_robot": per_robot(episodes, wall_seconds=wall_seconds),
    }
