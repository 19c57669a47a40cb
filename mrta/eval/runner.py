"""The evaluation harness: run a policy (learned or scripted) for a fixed number of episodes and
record each one as an ``EpisodeLog``.

Every arena runs exactly ``episodes / arenas`` episodes and later ones are discarded, so arenas
whose episodes end early (collisions) are not over-represented. Poses are read from
``env.snapshot()`` after every step, before the partial reset, so the final step is kept.

Episode ``j`` (arena ``j % arenas``, that arena's ``j // arenas``-th episode) is spawned from
its own seed ``episode_seed(seed, j)``, each arena reset on its own. Where every episode draws a
new layout (``protocol=independent``), the episodes do not depend on which policy ran, when
other arenas' episodes ended, or how many arenas ran together: two reports of the same ``seed``
and ``episodes`` hold the same episodes under the same indices, for paired comparisons (exact
where the scenario draws nothing while stepping: lidar noise 0 and ``moving_obstacles.motion:
bounce``, as shipped).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.envs.utils import ExplorationType, set_exploration_type, step_mdp
from tqdm import tqdm

from mrta.envs import MultiRobotEnv
from mrta.eval.metrics import EpisodeLog

PROTOCOLS = {
    "independent": {"goals": {"resample": "every_episode"}},
    "paper": {"goals": {"resample": "every_n_episodes", "resample_every": 5}},
}
"""Scenario overrides of each evaluation protocol: new goals every episode, or the paper's test
(goals re-drawn every 5 episodes)."""


def episode_seed(seed: int, index: int) -> int:
    """The generator seed that spawns episode ``index`` of an evaluation seeded with ``seed``."""
    return int(np.random.SeedSequence([seed, index]).generate_state(1, np.uint32)[0])


def _reset_arena(env: MultiRobotEnv, td: TensorDictBase, arena: int, seed: int) -> TensorDictBase:
    """Start a new episode in ``arena`` alone, spawned from ``seed``."""
    env.seed_spawner(seed)
    mask = torch.zeros(env.batch_size[0], 1, dtype=torch.bool, device=env.device)
    mask[arena] = True
    td.set("_reset", mask)
    return env.reset(td)


LAYOUT_KEYS = ("arena_size", "circ_pos", "circ_r", "circ_active", "box_pos", "box_half", "box_yaw", "box_active",
               "mov_pos", "mov_r", "mov_active")


@dataclass
class RunResult:
    episodes: list[EpisodeLog]
    wall_seconds: float
    """Time the whole harness ran."""
    inference_seconds: float
    """Time spent in the policy."""
    actions: int
    """Robot actions the policy produced for driving robots."""
    frames: list[np.ndarray] = field(default_factory=list)
    """RGB frames of arena 0's first ``record_episodes`` episodes (for GIFs)."""
    frame_episode: list[int] = field(default_factory=list)
    """Which of those episodes each frame belongs to."""

    @property
    def inference_ms_per_action(self) -> float:
        return 1e3 * self.inference_seconds / max(self.actions, 1)


def run_episodes(
    env: MultiRobotEnv,
    policy: Callable[[TensorDictBase], TensorDictBase],
    *,
    episodes: int,
    seed: int,
    sample: bool = False,
    record_episodes: int = 0,
    frame_size: int = 320,
    progress: bool = False,
) -> RunResult:
    """``episodes`` (a positive multiple of the env's arenas) episodes of ``policy``."""
    B = env.batch_size[0]
    if episodes < 1 or episodes % B:
        raise ValueError(f"episodes must be a positive multiple of the {B} arenas, got {episodes}")
    per_arena = episodes // B
    dt = env.spec.episode.control_period
    td = env.reset()
    env.set_seed(seed)  # forget the layouts just drawn (a paper-protocol layout is kept 5 episodes)
    for i in range(B):
        td = _reset_arena(env, td, i, episode_seed(seed, i))
    counts = np.zeros(B, dtype=np.int64)
    logs: list[EpisodeLog] = []
    frames: list[np.ndarray] = []
    frame_ep: list[int] = []

    def fresh(i: int, snap: dict) -> dict:
        R = int(snap["robot_active"][i].sum())
        movers = snap["mov_active"][i]
        return {"pos": [snap["robot_pos"][i, :R].copy()], "yaw": [snap["robot_yaw"][i, :R].copy()],
                "movers": [snap["mov_pos"][i][movers].copy()], "mover_slots": movers.copy(), "cmd": [], "acting": [], "R": R,
                "arrival": np.full(R, np.nan), "collision": np.full(R, np.nan), "occupied": 0,
                "cause": np.zeros(R, dtype=np.int64), "struck": np.zeros(R, dtype=bool),
                "at_goal": np.zeros(R, dtype=bool), "goals": snap["goal_pos"][i][snap["goal_active"][i]].copy(),
                "layout": {k: snap[k][i].copy() for k in LAYOUT_KEYS}}

    snap = _np(env.snapshot())
    bufs = [fresh(i, snap) for i in range(B)]
    if record_episodes:
        frames.append(env.render(0, size=frame_size))
        frame_ep.append(0)
    inference, actions = 0.0, 0
    mode = ExplorationType.RANDOM if sample else ExplorationType.DETERMINISTIC
    t_start = time.perf_counter()
    # the bar is closed however the loop ends, so an interrupt's message is the last line
    bar = tqdm(total=episodes, unit="episodes", dynamic_ncols=True, disable=not progress)
    with bar, torch.no_grad(), set_exploration_type(mode):
        while bool((counts < per_arena).any()):
            acting = td["agents", "active"].squeeze(-1).cpu().numpy()
            t0 = time.perf_counter()
            td = policy(td)
            inference += time.perf_counter() - t0
            actions += int(acting.sum())
            out = env.step(td)
            nxt = out["next"]
            snap = _np(env.snapshot())
            if record_episodes and counts[0] < record_episodes:
                frames.append(env.render(0, size=frame_size))
                frame_ep.append(int(counts[0]))
            done = nxt["done"].view(-1).cpu().numpy()
            reached = nxt["agents", "reached_goal"].squeeze(-1).cpu().numpy()
            collided = nxt["agents", "collision"].squeeze(-1).cpu().numpy()
            cause = nxt["agents", "episode_collision_cause"].squeeze(-1).cpu().numpy()  # latched by the env
            struck = nxt["agents", "collision_struck"].squeeze(-1).cpu().numpy()
            at_claimed = nxt["agents", "at_claimed_goal"].squeeze(-1).cpu().numpy()
            t_now = snap["time"]
            for i in range(B):
                if counts[i] >= per_arena:
                    continue
                b, R = bufs[i], bufs[i]["R"]
                b["pos"].append(snap["robot_pos"][i, :R].copy())
                b["yaw"].append(snap["robot_yaw"][i, :R].copy())
                b["movers"].append(snap["mov_pos"][i][b["mover_slots"]].copy())
                b["cmd"].append(snap["robot_cmd"][i, :R].copy())
                b["acting"].append(acting[i, :R].copy())
                hit = reached[i, :R] & np.isnan(b["arrival"])
                b["arrival"][hit] = t_now[i]
                crash = collided[i, :R] & np.isnan(b["collision"])
                b["collision"][crash] = t_now[i]
                b["cause"] = cause[i, :R].copy()
                b["struck"][crash] = struck[i, :R][crash]
                b["occupied"] += int((at_claimed[i, :R] & ~b["at_goal"]).sum())
                b["at_goal"] = at_claimed[i, :R].copy()
            for i in np.nonzero(done)[0]:
                if counts[i] >= per_arena:
                    continue
                b, R = bufs[i], bufs[i]["R"]
                owner = snap["goal_owner"][i][snap["goal_active"][i]]
                claimed = np.full(R, -1, dtype=np.int64)
                for g, r in enumerate(owner):
                    if 0 <= r < R:
                        claimed[r] = g
                logs.append(EpisodeLog(
                    success=bool(nxt["success"].view(-1)[i]),
                    collision=bool(nxt["episode_collision"].view(-1)[i]),
                    timeout=bool(nxt["truncated"].view(-1)[i]),
                    duration=float(t_now[i]),
                    control_period=dt,
                    positions=np.stack(b["pos"]),
                    commands=np.stack(b["cmd"]),
                    acting=np.stack(b["acting"]),
                    goals=b["goals"],
                    claimed_goal=claimed,
                    arrival_time=b["arrival"],
                    collision_time=b["collision"],
                    collision_cause=b["cause"],
                    collision_struck=b["struck"],
                    occupied_events=b["occupied"],
                    tolerance=float(snap["tolerance"][i]),
                    arena=int(i),
                    index=int(counts[i]) * B + int(i),
                    layout_seed=episode_seed(seed, int(counts[i]) * B + int(i)),
                    layout=b["layout"],
                    headings=np.stack(b["yaw"]),
                    mover_positions=np.stack(b["movers"]),
                ))
                counts[i] += 1
                bar.update(1)
            td = step_mdp(out)
            restart = np.nonzero(done & (counts < per_arena))[0]  # an arena with all its episodes stays as it ended
            if len(restart):
                for i in restart:
                    td = _reset_arena(env, td, int(i), episode_seed(seed, int(counts[i]) * B + int(i)))
                snap = _np(env.snapshot())
                for i in restart:
                    bufs[i] = fresh(i, snap)
                if record_episodes and 0 in restart and counts[0] < record_episodes:
                    frames.append(env.render(0, size=frame_size))
                    frame_ep.append(int(counts[0]))
    wall = time.perf_counter() - t_start
    logs.sort(key=lambda ep: ep.index)
    return RunResult(logs, wall, inference, actions, frames, frame_ep)


def _np(snap: dict[str, torch.Tensor]) -> dict[str, np.ndarray]:
    return {k: v.cpu().numpy() for k, v in snap.items()}
