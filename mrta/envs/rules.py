"""The episode rules as functions of state and events: who claims which goal, what the episode
remembers of its collisions, when it ends, and when the next one gets a new layout. Pure
functions of the arena state's groups (``mrta.envs.state``: ``[B, R]`` robots, ``[B, G]``
goals, ``[B]`` episode clock) and a step's events; ``World.step`` applies them after its backend has moved everything, ``World.reset``
asks ``relayout`` which arenas draw a new layout."""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import Tensor

from mrta.envs.scenario_sections import Goals as GoalsSpec
from mrta.envs.state import Episode, Goals, Robots


class Claims(NamedTuple):
    owner: Tensor
    """``[B, G]`` the robot holding each goal (-1: free)."""
    claimed: Tensor
    """``[B, R]`` robots that claimed a goal this step."""
    occupied: Tensor
    """``[B, R]`` robots within tolerance of a goal another robot holds (and claiming none)."""


def _last(x: Tensor) -> Tensor:
    """``[B, R, G]`` as a contiguous ``[B, G, R]``, so that CPU ``argmin``/``argmax`` over robots
    run over a contiguous inner dimension (their fast case; same result as the strided one)."""
    return x.transpose(1, 2).contiguous()


def claim_goals(robots: Robots, goals: Goals, episode: Episode, moving: Tensor) -> Claims:
    """Each driving robot (``moving``, ``[B, R]``) claims the nearest unclaimed active goal within
    the episode's ``tolerance``; when two robots reach the same goal in the same step the closer
    one (then the lower index) wins."""
    robot_pos, goal_owner = robots.pos, goals.owner
    R, G = robot_pos.shape[1], goals.pos.shape[1]
    dist = (robot_pos.unsqueeze(2) - goals.pos.unsqueeze(1)).norm(dim=-1)  # [B, R, G]
    within = (dist <= episode.tolerance.view(-1, 1, 1)) & goals.active.unsqueeze(1) & moving.unsqueeze(-1)
    free = within & (goal_owner < 0).unsqueeze(1)
    choice = torch.where(free, dist, torch.inf).argmin(dim=-1)  # [B, R]
    wants = free.any(-1)
    pick = torch.nn.functional.one_hot(choice, G).bool() & wants.unsqueeze(-1)  # [B, R, G]
    winner = _last(torch.where(pick, dist, torch.inf)).argmin(-1)  # [B, G]
    claimed = wants & (winner.gather(1, choice) == torch.arange(R, device=robot_pos.device))
    won = pick & claimed.unsqueeze(-1)
    owner = torch.where(won.any(1), _last(won.float()).argmax(-1), goal_owner)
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


def episode_end(robots: Robots, goals: Goals, episode: Episode, claimed: Tensor, collided: Tensor) -> Ending:
    """Who stops and which episodes end after a step whose ``claimed`` and ``collided`` robots
    (``[B, R]``) are given, with ``goals.owner`` and ``episode.time`` already updated by it.
    ``episode.end_episode``: a collision ends the whole episode (the paper), else only the robot
    that collided."""
    end_agent = ~episode.end_episode.unsqueeze(-1)
    done = robots.done | claimed | (collided & end_agent)
    n_claimable = torch.minimum(robots.active.sum(-1), goals.active.sum(-1))
    crash_end = (collided & ~end_agent).any(-1)
    success = ((goals.owner >= 0).sum(-1) >= n_claimable) & ~crash_end
    all_stopped = ~(robots.active & ~done).any(-1)
    terminated = success | crash_end | all_stopped
    truncated = (episode.time >= episode.t_max - 1e-6) & ~terminated
    return Ending(done, success, terminated, truncated)


class CollisionRecord(NamedTuple):
    collision: Tensor
    """``[B]`` some robot collided since the episode started (``Episode.collision``)."""
    cause: Tensor
    """``[B, R]`` what each robot first hit this episode (``Robots.cause``; 0: nothing)."""


def record_collisions(robots: Robots, episode: Episode, collided: Tensor, cause: Tensor) -> CollisionRecord:
    """The episode's collision record after a step whose ``collided`` robots hit ``cause``
    (``[B, R]``, a ``physics.CONTACT_CAUSES`` code): a robot's first cause is kept."""
    return CollisionRecord(episode.collision | collided.any(-1),
                           torch.where((robots.cause == 0) & collided, cause, robots.cause))


class Relayout(NamedTuple):
    new: Tensor
    """``[N]`` bool: the arena draws a new layout of goals and obstacles."""
    since_layout: Tensor
    """``[N]`` episodes since the arena's layout was drawn (0 where ``new``)."""


def relayout(spec: GoalsSpec, episode: Episode, stage_id: int) -> Relayout:
    """Which arenas draw a new layout for the episode they start (``goals.resample``): every
    episode, after a success (``on_success``) or after ``resample_every`` episodes on one, and
    always for an arena's first episode and its first of a new stage. ``episode`` is the
    ``[N]`` clock of those arenas as their last episode left it; ``stage_id`` the new one's stage."""
    done_eps = episode.since_layout + 1
    if spec.resample == "every_episode":
        new = torch.ones_like(episode.has_layout)
    elif spec.resample == "on_success":
        new = episode.last_success
    else:
        new = done_eps >= spec.resample_every
    new = new | (episode.stage_id != stage_id) | ~episode.has_layout
    return Relayout(new, torch.where(new, 0, done_eps))


def goal_fraction(claimed_goal: Tensor, goals: Tensor) -> Tensor:
    """The fraction of an episode's goals that robots claimed: robots holding a goal
    (``claimed_goal >= 0``, ``[..., R]``, -1 for unused slots too) over the episode's active goals
    (``goals``, ``[...]``; at least one counted). The one definition of ``goal_rate``."""
    return (claimed_goal >= 0).sum(-1) / goals.clamp_min(1)
