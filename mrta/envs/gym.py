"""The task as a ``gymnasium.Env`` driving all robots jointly, for gymnasium tools.

    import gymnasium, mrta
    env = gymnasium.make("mrta/MultiRobotTaskNav-v0", scenario="full", robots={"count": 2})

One arena. Observations are a ``Dict`` of the TorchRL environment's per-robot entries
(leading dimension ``R``, the robot slots) plus ``active``; the action is a ``MultiDiscrete``
of shape ``(2, R)``: row 0 the linear bins, row 1 the angular bins (17 each). The reward is
the team's: the sum over robots (each robot's own is in ``info["rewards"]``).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import gymnasium
import numpy as np
import torch
from gymnasium import spaces

from mrta.envs.actions import ACTION_BINS
from mrta.envs.env import make_env
from mrta.envs.scenario import ScenarioSpec


def one_arena_env(owner: str, scenario: str | dict, render_mode: str | None, overrides: dict[str, Any]):
    """The one-arena ``MultiRobotEnv`` behind an adapter (``owner`` names it in errors), after
    checking ``render_mode`` and that every override names a scenario section (a plain
    TypeError, which wrappers such as torchrl's GymEnv expect)."""
    if render_mode not in (None, "rgb_array"):
        hint = " (for a window: gymnasium.wrappers.HumanRendering around render_mode='rgb_array')" if (
            render_mode == "human" and owner == "MultiRobotGymEnv") else ""
        raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}{hint}")
    sections = {f.name for f in dataclasses.fields(ScenarioSpec)}
    for key in overrides:
        if key.split(".")[0] not in sections:
            raise TypeError(f"{owner}() got an unexpected keyword argument '{key}' (scenario sections: {sorted(sections)})")
    return make_env(scenario, num_envs=1, **overrides)


def robot_spaces(spec: ScenarioSpec, lead: tuple[int, ...] = ()) -> dict[str, spaces.Space]:
    """The spaces of one robot's observation entries (``lead`` dimensions in front, e.g. the
    robot slots): ``("agents", "observation")`` of the TorchRL environment, masks as int8 0/1
    boxes (torchrl's GymEnv converts only 1-D MultiBinary spaces)."""
    R, G, H, L = spec.robots.slots, spec.goals.slots, spec.observation.history, spec.lidar_bins
    box = lambda *shape, low=-np.inf: spaces.Box(low, np.inf, (*lead, *shape), np.float32)  # noqa: E731
    out: dict[str, spaces.Space] = {
        "goals": box(H, 4, G),
        "others": box(H, R - 1, 4, G),
        "lidar": box(H, 2, L),
        "time": box(1, low=0.0),
        "goal_mask": spaces.Box(0, 1, (*lead, G), np.int8),
        "other_mask": spaces.Box(0, 1, (*lead, R - 1), np.int8),
    }
    if spec.observation.claimed_flags:
        out["goal_claimed"] = spaces.Box(0.0, 1.0, (*lead, G), np.float32)
    if spec.observation.movers:
        out["movers"] = box(spec.observation.movers, 4)
        out["mover_mask"] = spaces.Box(0, 1, (*lead, spec.observation.movers), np.int8)
    if spec.observation.assignment:
        out["goal_assigned"] = spaces.Box(0.0, 1.0, (*lead, G), np.float32)
    return out


class MultiRobotGymEnv(gymnasium.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, scenario: str | dict = "full", render_mode: str | None = None, **overrides: Any) -> None:
        self.render_mode = render_mode
        self.env = one_arena_env("MultiRobotGymEnv", scenario, render_mode, overrides)
        spec = self.env.spec
        R = spec.robots.slots
        self.metadata = {**self.metadata, "render_fps": round(1.0 / spec.episode.control_period)}
        obs = robot_spaces(spec, (R,))
        obs["active"] = spaces.Box(0, 1, (R,), np.int8)
        self.observation_space = spaces.Dict(obs)
        self.action_space = spaces.MultiDiscrete(np.full((2, R), ACTION_BINS, dtype=np.int64))
        self.R = R
        self._td = None

    def _obs(self, td) -> dict[str, np.ndarray]:
        o = td["agents", "observation"]
        out = {}
        for k, space in self.observation_space.spaces.items():
            v = td["agents", "active"].squeeze(-1) if k == "active" else o[k]
            out[k] = v[0].cpu().numpy().astype(space.dtype)
        return out

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self.env.set_seed(seed)
        elif self._td is None:  # first reset without a seed: draw one from gymnasium's generator
            self.env.set_seed(int(self.np_random.integers(2**31)))
        self._td = self.env.reset()
        return self._obs(self._td), {"stage_id": int(self._td["stage_id"])}

    def step(self, action):
        if self._td is None:
            raise RuntimeError("call reset() before step()")
        a = np.asarray(action)
        if a.shape != (2, self.R):
            raise ValueError(f"action must have shape (2, {self.R}) (linear bins, angular bins), got {a.shape}")
        if not np.issubdtype(a.dtype, np.integer):
            raise ValueError(f"action must hold integer bin indices, got dtype {a.dtype}")
        td = self._td.clone(False)
        td["agents", "action", "linear"] = torch.as_tensor(a[0], dtype=torch.int64).view(1, self.R)
        td["agents", "action", "angular"] = torch.as_tensor(a[1], dtype=torch.int64).view(1, self.R)
        nxt = self.env.step(td)["next"]
        self._td = nxt
        rewards = nxt["agents", "reward"][0, :, 0].cpu().numpy()
        info = {
            "rewards": rewards,
            "success": bool(nxt["success"]),
            "collision": nxt["agents", "collision"][0, :, 0].cpu().numpy(),
            "reached_goal": nxt["agents", "reached_goal"][0, :, 0].cpu().numpy(),
        }
        return self._obs(nxt), float(rewards.sum()), bool(nxt["terminated"]), bool(nxt["truncated"]), info

    def render(self):
        if self.render_mode == "rgb_array":
            return self.env.render(0)
        return None

    def close(self) -> None:
        self.env.close()
