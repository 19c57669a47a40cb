"""Per-episode outcomes read from a collected batch: what the curriculum's measures average over."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDictBase

from mrta.collectors.factory import EPISODE_REWARD
from mrta.envs.physics import CONTACT_CAUSES
from mrta.envs.rules import goal_fraction


@dataclass(frozen=True)
class EpisodeOutcomes:
    """One entry per episode that ended in the batch (all ``[n]``)."""

    stage_id: torch.Tensor
    """The stage the episode was drawn from (a replayed stage keeps its own id)."""
    success: torch.Tensor
    """The episode was won (``mrta.envs.rules.Ending.success``)."""
    collision: torch.Tensor
    """Some robot collided during the episode (``episode_collision``; under ``end_agent`` the
    episode goes on after it)."""
    timeout: torch.Tensor
    """Truncated at T_max."""
    goal_rate: torch.Tensor
    """Fraction of the episode's goals that robots claimed."""
    robot_return: torch.Tensor
    """``[n, R]`` each robot's return (0 for a slot not in the episode)."""
    in_episode: torch.Tensor
    """``[n, R]`` the slots that took part in the episode."""
    cause: torch.Tensor
    """``[n, R]`` what each robot first hit (a ``CONTACT_CAUSES`` code; 0: nothing, or no robot)."""

    def __len__(self) -> int:
        return int(self.stage_id.numel())

    @property
    def mean_reward(self) -> torch.Tensor:
        """``[n]`` the return per robot, averaged over the episode's robots."""
        return (self.robot_return * self.in_episode).sum(-1) / self.in_episode.sum(-1).clamp_min(1)

    def robot_mean_reward(self) -> dict[int, float]:
        """Per robot slot that took part in some episode, its mean return over those episodes."""
        used = self.in_episode
        return {r: float(self.robot_return[:, r][used[:, r]].mean()) for r in range(used.shape[-1]) if used[:, r].any()}

    def measure(self, name: str) -> torch.Tensor:
        """The per-episode values a measure averages (rates as 0/1 floats)."""
        value = {
            "success_rate": self.success,
            "collision_rate": self.collision,
            "timeout_rate": self.timeout,
            "goal_rate": self.goal_rate,
            "mean_reward": self.mean_reward,
        }[name]
        return value.float()

    def collision_by_cause(self) -> dict[str, torch.Tensor]:
        """Per kind of thing hit (``CONTACT_CAUSES[1:]``), the episodes in which some robot's first
        hit was one (0/1 floats, averaged into rates of episodes like ``collision_rate``; the
        evaluation report's ``collisions_by_cause`` counts robots instead)."""
        return {name: (self.cause == code).any(-1).float() for code, name in enumerate(CONTACT_CAUSES) if code}

    def select(self, mask: torch.Tensor) -> EpisodeOutcomes:
        return EpisodeOutcomes(**{k: getattr(self, k)[mask] for k in self.__dataclass_fields__})

    @classmethod
    def from_batch(cls, data: TensorDictBase) -> EpisodeOutcomes:
        """The episodes that ended anywhere in a ``[..., T]`` batch of the training environment."""
        nxt = data["next"]
        done = nxt["done"].squeeze(-1)
        agents = nxt["agents"][done]  # [n, R]
        used = agents["slot_active"].squeeze(-1)
        goals = agents["observation", "goal_mask"].any(1).sum(-1)  # [n] active goals
        claimed_goal = agents["claimed_goal"].squeeze(-1).masked_fill(~used, -1)
        reward = agents.get(EPISODE_REWARD[1]).squeeze(-1) if EPISODE_REWARD[1] in agents.keys() else torch.zeros(used.shape)
        return cls(
            stage_id=nxt["stage_id"].squeeze(-1)[done],
            success=nxt["success"].squeeze(-1)[done],
            collision=nxt["episode_collision"].squeeze(-1)[done],
            timeout=nxt["truncated"].squeeze(-1)[done],
            goal_rate=goal_fraction(claimed_goal, goals).float(),
            robot_return=reward * used,
            in_episode=used,
            cause=agents["episode_collision_cause"].squeeze(-1),
        )
