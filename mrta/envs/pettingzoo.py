"""The task as a PettingZoo ``ParallelEnv``: one agent per robot, for MARL libraries.

    from mrta.envs.pettingzoo import parallel_env
    env = parallel_env("full")
    obs, infos = env.reset(seed=0)
    obs, rewards, terminations, truncations, infos = env.step(
        {a: env.action_space(a).sample() for a in env.agents})

One arena. Agents are ``robot_0 .. robot_{R-1}`` (``possible_agents``: every slot; ``agents``:
the robots active in this episode that still drive). Each agent observes its own view (a
``Dict`` of the TorchRL environment's per-robot entries: goals, others, lidar, time, masks)
and acts with ``MultiDiscrete([17, 17])``: the linear and the angular bin. Rewards are per
robot; ``infos`` hold ``collision``, ``collision_cause`` (an index into
``mrta.envs.CONTACT_CAUSES``), ``reached_goal``, ``success`` and ``stage_id``. A robot that parks on a goal terminates; when the episode ends (every goal claimed, a
collision under ``end_episode``, or nobody left driving) every remaining robot terminates, and
at ``T_max`` they are truncated. Actions of agents that are not live are ignored, as torchrl's
``PettingZooWrapper`` sends one for every agent.

``pip install 'mrta[pettingzoo]'`` (included in ``dev``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from pettingzoo import ParallelEnv

from mrta.envs.actions import ACTION_BINS, ACTION_KEYS
from mrta.envs.gym import one_arena_env, robot_spaces


class MultiRobotParallelEnv(ParallelEnv):
    metadata = {"name": "mrta_v0", "render_modes": ["rgb_array"], "render_fps": 10, "is_parallelizable": True}

    def __init__(self, scenario: str | dict = "full", render_mode: str | None = None, **overrides: Any) -> None:
        self.render_mode = render_mode
        self.env = one_arena_env("MultiRobotParallelEnv", scenario, render_mode, overrides)
        spec = self.env.spec
        self.metadata = {**self.metadata, "render_fps": round(1.0 / spec.episode.control_period)}
        self.possible_agents = [f"robot_{i}" for i in range(spec.robots.slots)]
        self.agents: list[str] = []
        self._obs_space = spaces.Dict(robot_spaces(spec))
        self._act_space = {a: spaces.MultiDiscrete([ACTION_BINS, ACTION_BINS]) for a in self.possible_agents}
        self._td = None
        self._seeded = False

    def observation_space(self, agent: str) -> spaces.Space:
        """The same object on every call (one space shared by all robots)."""
        if agent not in self.possible_agents:
            raise KeyError(f"unknown agent {agent!r} (agents: {self.possible_agents})")
        return self._obs_space

    def action_space(self, agent: str) -> spaces.Space:
        return self._act_space[agent]

    def _observations(self, td, agents: list[str]) -> dict[str, dict[str, np.ndarray]]:
        o = td["agents", "observation"]
        arrays = {k: o[k][0].cpu().numpy().astype(space.dtype) for k, space in self._obs_space.spaces.items()}
        return {a: {k: v[self.possible_agents.index(a)] for k, v in arrays.items()} for a in agents}

    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self.env.set_seed(int(seed))
        elif not self._seeded:  # first reset without a seed: a fresh one
            self.env.set_seed(int(np.random.default_rng().integers(2**31)))
        self._seeded = True
        self._td = self.env.reset()
        active = self._td["agents", "active"][0, :, 0].tolist()
        self.agents = [a for a, on in zip(self.possible_agents, active, strict=True) if on]
        infos = {a: self._info(self._td, self.possible_agents.index(a)) for a in self.agents}
        return self._observations(self._td, self.agents), infos

    @staticmethod
    def _info(td, i: int) -> dict[str, int | bool]:
        """The same numeric keys after reset and every step (torchrl's wrapper builds its
        spec from the first): ``collision_cause`` indexes ``mrta.envs.CONTACT_CAUSES``."""
        ag = td["agents"]
        return {"collision": bool(ag["collision"][0, i, 0]), "collision_cause": int(ag["collision_cause"][0, i, 0]),
                "reached_goal": bool(ag["reached_goal"][0, i, 0]), "success": bool(td["success"][0]),
                "stage_id": int(td["stage_id"][0])}

    def step(self, actions: dict[str, Any]):
        if self._td is None:
            raise RuntimeError("call reset() before step()")
        if not self.agents:
            raise RuntimeError("the episode is over (no live agents): call reset()")
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise KeyError(f"no action for live agent(s) {missing}")
        unknown = [a for a in actions if a not in self.possible_agents]
        if unknown:
            raise KeyError(f"actions for unknown agent(s) {unknown} (agents: {self.possible_agents})")
        R = len(self.possible_agents)
        bins = np.zeros((2, R), dtype=np.int64)  # not-live robots do not act: their bins are ignored
        for a in self.agents:
            act = np.asarray(actions[a])
            if act.shape != (2,):
                raise ValueError(f"action of {a} must have shape (2,) (linear bin, angular bin), got {act.shape}")
            if not np.issubdtype(act.dtype, np.integer):
                raise ValueError(f"action of {a} must hold integer bin indices, got dtype {act.dtype}")
            bins[:, self.possible_agents.index(a)] = act
        td = self._td.clone(False)
        for row, key in enumerate(ACTION_KEYS):
            td[key] = torch.as_tensor(bins[row]).view(1, R)
        nxt = self.env.step(td)["next"]
        self._td = nxt
        live = self.agents
        col = lambda key: nxt["agents", key][0, :, 0].cpu().numpy()  # noqa: E731
        reward, term, trunc = col("reward"), col("terminated"), col("truncated")
        index = {a: self.possible_agents.index(a) for a in live}
        rewards = {a: float(reward[i]) for a, i in index.items()}
        terminations = {a: bool(term[i]) for a, i in index.items()}
        truncations = {a: bool(trunc[i]) for a, i in index.items()}
        infos = {a: self._info(nxt, i) for a, i in index.items()}
        obs = self._observations(nxt, live)
        self.agents = [a for a in live if not (terminations[a] or truncations[a])]
        return obs, rewards, terminations, truncations, infos

    def render(self):
        if self.render_mode == "rgb_array":
            return self.env.render(0)
        return None

    def close(self) -> None:
        self.env.close()


def parallel_env(scenario: str | dict = "full", render_mode: str | None = None, **overrides: Any) -> MultiRobotParallelEnv:
    """``MultiRobotParallelEnv(scenario, render_mode, **overrides)``, PettingZoo's naming."""
    return MultiRobotParallelEnv(scenario, render_mode=render_mode, **overrides)
