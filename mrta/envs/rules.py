"""The episode rules as functions of state and events: who claims which goal, and when an
episode ends. Pure tensor functions (``[B, R]`` robots, ``[B, G]`` goals); ``World.step``
applies them after its backend has moved everything."""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import Tensor


class Claims(NamedTuple):
    owner: Tensor
    """``[B, G]`` the robot holding each goal (-1: free)."""
    claimed: Tensor
    """``[B, R]`` robots that claimed a goal this step."""
    occupied: Tensor
    """``[B, R]`` robots within tolerance of a goal another robot holds (and claiming none)."""


def claim_goals(robot_pos: Tensor, goal_pos: Tensor, goal_active: Tensor, goal_owner: Tensor, tolerance: Tensor,
                moving: Tensor) -> Claims:
    """Each driving robot (``moving``) claims the nearest unclaimed active goal within
    ``tolerance`` (``[B]``); when two robots reach the same goal in the same step the closer one
    (then the lower index) wins."""
    R, G = robot_pos.shape[1], goal_pos.shape[1]
    dist = (robot_pos.unsqueeze(2) - goal_pos.unsqueeze(1)).norm(dim=-1)  # [B, R, G]
    within = (dist <= tolerance.view(-1, 1, 1)) & goal_active.unsqueeze(1) & moving.unsqueeze(-1)
    free = within & (goal_owner < 0).unsqueeze(1)
    choice = torch.where(free, dist, torch.inf).argmin(dim=-1)  # [B, R]
    wants = free.any(-1)
    pick = torch.nn.functional.one_hot(choice, G).bool() & wants.unsqueeze(-1)  # [B, R, G]
    winner = torch.where(pick, dist, torch.inf).argmin(dim=1)  # [B, G]
    claimed = wants & (winner.gather(1, choice) == torch.arange(R, device=robot_pos.device))
    won = pick & claimed.unsqueeze(-1)
    owner = torch.where(won.any(1), won.float().argmax(1), goal_owner)
    return Claims(owner, claimed, within.any(-1) & ~claimed)


class Ending(NamedTuple):
    robot_done: Tensor
    """``[B, R]`` robots that stopped for the episode: parked on a goal, or crashed under ``end_agent``."""
    success: Tensor
    """``[B]`` the episode is won: as many goals claimed as the arena can fill
    (``min(robots, goals)``, each by a distinct robot) and no collision ended the episode in the
    same step. The one definition: training statistics, the curriculum and evaluation read it."""
    terminated: Tensor
    """``[B]`` success, a collision under ``end_episode``, or every robot stopped."""
    truncated: Tensor
    """``[B]`` the time limit was reached first."""


def episode_end(robot_active: Tensor, robot_done: Tensor, goal_active: Tensor, goal_owner: Tensor, claimed: Tensor,
                collided: Tensor, end_episode: Tensor, time: Tensor, t_max: Tensor) -> Ending:
    """Who stops and which episodes end after a step. ``end_episode`` ``[B]``: a collision ends
    the whole episode (the paper), else only the robot that collided."""
    end_agent = ~end_episode.unsqueeze(-1)
    done = robot_done | claimed | (collided & end_agent)
    n_claimable = torch.minimum(robot_active.sum(-1), goal_active.sum(-1))
    crash_end = (collided & ~end_agent).any(-1)
    success = ((goal_owner >= 0).sum(-1) >= n_claimable) & ~crash_end
    all_stopped = ~(robot_active & ~done).any(-1)
    terminated = success | crash_end | all_stopped
    truncated = (time >= t_max - 1e-6) & ~terminated
    return Ending(done, success, terminated, truncated)
