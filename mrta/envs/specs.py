"""The TorchRL specs of ``MultiRobotEnv``: what every step's tensordict holds, with its shape.

Batch ``[B]``, agent slots ``R``, goal slots ``G``, history ``H``, lidar bins ``L``, tracked
movers ``K``; the layout is fixed by the scenario's slots for the whole run (a stage may
activate fewer).
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from torchrl.data import Categorical, Composite, Unbounded

from mrta.envs.actions import ACTION_BINS
from mrta.envs.physics import CONTACT_CAUSES
from mrta.envs.scenario import ScenarioSpec


class EnvSpecs(NamedTuple):
    observation: Composite
    action: Composite
    reward: Composite
    done: Composite


def env_specs(spec: ScenarioSpec, num_envs: int, reward_terms: list[str], device: torch.device) -> EnvSpecs:
    """The specs of ``num_envs`` arenas of ``spec``; ``reward_terms`` names the per-robot
    entries under ``("agents", "reward_terms")``."""
    B, R, G = num_envs, spec.robots.slots, spec.goals.slots
    H, L, dev = spec.observation.history, spec.lidar_bins, device
    f = lambda *s: Unbounded(shape=(B, R, *s), device=dev)  # noqa: E731
    flag = lambda *s: Categorical(2, shape=(B, *s), dtype=torch.bool, device=dev)  # noqa: E731
    cause = lambda: Categorical(len(CONTACT_CAUSES), shape=(B, R, 1), dtype=torch.int64, device=dev)  # noqa: E731
    obs = {
        "goals": f(H, 4, G),
        "others": f(H, R - 1, 4, G),
        "lidar": f(H, 2, L),
        "time": f(1),
        "goal_mask": flag(R, G),
        "other_mask": flag(R, R - 1),
    }
    if spec.observation.claimed_flags:
        obs["goal_claimed"] = f(G)
    if spec.observation.movers:
        obs["movers"] = f(spec.observation.movers, 4)
        obs["mover_mask"] = flag(R, spec.observation.movers)
    if spec.observation.assignment:
        obs["goal_assigned"] = f(G)
    agents = Composite(
        observation=Composite(obs, shape=(B, R), device=dev),
        active=flag(R, 1),
        slot_active=flag(R, 1),
        collision=flag(R, 1),
        collision_cause=cause(),
        episode_collision_cause=cause(),
        collision_struck=flag(R, 1),
        reached_goal=flag(R, 1),
        at_claimed_goal=flag(R, 1),
        claimed_goal=Unbounded(shape=(B, R, 1), dtype=torch.int64, device=dev),
        reward_terms=Composite({name: f(1) for name in reward_terms}, shape=(B, R), device=dev),
        shape=(B, R),
        device=dev,
    )
    observation = Composite(
        agents=agents,
        success=flag(1),
        episode_collision=flag(1),
        stage_id=Unbounded(shape=(B, 1), dtype=torch.int64, device=dev),
        shape=(B,),
        device=dev,
    )
    act = Categorical(ACTION_BINS, shape=(B, R), dtype=torch.int64, device=dev)
    action = Composite(
        agents=Composite(action=Composite(linear=act, angular=act.clone(), shape=(B, R)), shape=(B, R)),
        shape=(B,),
        device=dev,
    )
    reward = Composite(agents=Composite(reward=f(1), shape=(B, R)), shape=(B,), device=dev)
    done = {k: flag(1) for k in ("done", "terminated", "truncated")}
    agent_done = {k: flag(R, 1) for k in ("done", "terminated", "truncated")}
    return EnvSpecs(observation, action, reward,
                    Composite(**done, agents=Composite(agent_done, shape=(B, R)), shape=(B,), device=dev))
