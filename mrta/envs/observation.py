"""The paper's per-robot observation ``O = [O_c, O_o, O_l, O_t]`` with frame history.

- ``goals``  ``[H, 4, G]``: distance, bearing, and their time derivatives for every goal (O_c).
- ``others`` ``[H, R-1, 4, G]``: the same features seen from each other robot (O_o), ordered
  ``i+1, i+2, ...`` (mod R) so that every robot sees its team in the same relative order.
- ``lidar``  ``[H, 2, bins]``: readings and their time derivative (O_l), min-pooled to ``bins``.
- ``time``   ``[1]``: seconds since the episode started (O_t).
- ``movers`` ``[K, 4]`` (``observation.movers = K > 0``, not in the paper): the nearest tracked
  moving obstacles, centre and velocity in the robot's frame, with ``mover_mask`` ``[K]``.
- ``goal_assigned`` ``[G]`` (``observation.assignment``, not in the paper): one-hot of the goal
  the team's minimum-total-distance matching of its driving robots to the unclaimed goals gives
  this robot (``mrta.envs.matching.assignment_one_hot``), all 0 for a robot left without one.

Frames are newest first; a reset fills the whole history with the first frame (derivatives 0).
Inactive goals and robots are zero here and flagged by the masks.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
from torch import Tensor

from mrta.envs.scenario import ScenarioSpec


def wrap_angle(a: Tensor) -> Tensor:
    """Angles mapped to ``[-pi, pi)``."""
    return torch.remainder(a + math.pi, 2 * math.pi) - math.pi


def tracked_movers(robot_pos: Tensor, robot_yaw: Tensor, robot_active: Tensor, mov_pos: Tensor, mov_vel: Tensor,
                   mov_r: Tensor, mov_active: Tensor, k: int, reach: float) -> tuple[Tensor, Tensor]:
    """``[B, R, k, 4]`` the ``k`` nearest active moving obstacles whose surface is within
    ``reach`` of each active robot's centre, nearest first: centre ``(x, y)`` and velocity
    ``(vx, vy)`` in the robot's frame (x ahead, y to its left); zero where the ``[B, R, k]``
    mask is False (fewer in reach, or fewer slots than ``k``). Occlusion is not modelled: a
    tracker keeps a mover it saw a moment ago."""
    B, R, M = robot_pos.shape[0], robot_pos.shape[1], mov_pos.shape[1]
    c, s = robot_yaw.cos().unsqueeze(-1), robot_yaw.sin().unsqueeze(-1)  # [B, R, 1]

    def to_robot(v: Tensor) -> Tensor:  # [B, R, M, 2] world vectors into each robot's frame
        return torch.stack((c * v[..., 0] + s * v[..., 1], c * v[..., 1] - s * v[..., 0]), dim=-1)

    rel = mov_pos.unsqueeze(1) - robot_pos.unsqueeze(2)  # [B, R, M, 2]
    dist = rel.norm(dim=-1)
    seen = mov_active.unsqueeze(1) & robot_active.unsqueeze(-1) & (dist - mov_r.unsqueeze(1) <= reach)
    features = torch.cat((to_robot(rel), to_robot(mov_vel.unsqueeze(1).expand(B, R, M, 2))), dim=-1)
    n = min(k, M)
    order = torch.where(seen, dist, torch.inf).topk(n, dim=-1, largest=False).indices  # [B, R, n]
    mask = seen.gather(-1, order)
    features = features.gather(2, order.unsqueeze(-1).expand(B, R, n, 4)) * mask.unsqueeze(-1)
    if n < k:
        features = torch.cat((features, features.new_zeros(B, R, k - n, 4)), dim=2)
        mask = torch.cat((mask, mask.new_zeros(B, R, k - n)), dim=2)
    return features, mask


class ObserverState(NamedTuple):
    """What the observer keeps of ``B`` arenas between steps: the last frame (for derivatives)
    and the frame history, newest first."""

    dist: Tensor
    """``[B, R, G]`` distance from each robot to each goal now."""
    bearing: Tensor
    """``[B, R, G]`` bearing of each goal from each robot's heading now."""
    dist0: Tensor
    """``[B, R, G]`` the distances at the episode start."""
    lidar: Tensor
    """``[B, R, bins]`` the pooled readings now."""
    goals: Tensor
    """``[B, R, H, 4, G]`` the goal-feature history (O_c)."""
    scan: Tensor
    """``[B, R, H, 2, bins]`` the readings and their derivative, history (O_l)."""


class Observer:
    """Keeps the ``ObserverState`` of ``B`` arenas and builds each frame from the world's readings."""

    def __init__(self, spec: ScenarioSpec, num_envs: int, device: torch.device) -> None:
        self.spec = spec
        B, R, G = num_envs, spec.robots.slots, spec.goals.slots
        self.H, self.bins, self.dt = spec.observation.history, spec.lidar_bins, spec.episode.control_period
        z = lambda *s: torch.zeros(*s, device=device)  # noqa: E731
        self.state = ObserverState(z(B, R, G), z(B, R, G), z(B, R, G), z(B, R, self.bins),
                                   z(B, R, self.H, 4, G), z(B, R, self.H, 2, self.bins))
        # others[i, k] = (i + 1 + k) % R
        self.perm = (torch.arange(R, device=device).view(-1, 1) + torch.arange(1, R, device=device)) % R

    def polar(self, robot_pos: Tensor, robot_yaw: Tensor, goal_pos: Tensor) -> tuple[Tensor, Tensor]:
        d = goal_pos.unsqueeze(1) - robot_pos.unsqueeze(2)  # [B, R, G, 2]
        dist = d.norm(dim=-1)
        bearing = wrap_angle(torch.atan2(d[..., 1], d[..., 0]) - robot_yaw.unsqueeze(-1))
        return dist, bearing

    def pool(self, ranges: Tensor) -> Tensor:
        B, R, N = ranges.shape
        if N == self.bins:
            return ranges
        return ranges.view(B, R, self.bins, N // self.bins).amin(-1)

    def reset(self, idx: Tensor, dist: Tensor, bearing: Tensor, lidar: Tensor, valid: Tensor) -> None:
        """Start the history of environments ``idx`` from their current frame (``[n, ...]`` inputs)."""
        s = ObserverState(*(x.clone() for x in self.state))  # copy-on-write: the last observation references these
        s.dist[idx], s.bearing[idx], s.dist0[idx] = dist, bearing, dist
        lid = self.pool(lidar)
        s.lidar[idx] = lid
        zero = torch.zeros_like(dist)
        frame = torch.stack((dist, bearing, zero, zero), dim=2) * valid.unsqueeze(2)  # [n, R, 4, G]
        s.goals[idx] = frame.unsqueeze(2).expand(-1, -1, self.H, -1, -1)
        scan = torch.stack((lid, torch.zeros_like(lid)), dim=2)
        s.scan[idx] = scan.unsqueeze(2).expand(-1, -1, self.H, -1, -1)
        self.state = s

    def step(self, dist: Tensor, bearing: Tensor, lidar: Tensor, valid: Tensor) -> None:
        """Append the frame of every environment (``[B, ...]`` inputs)."""
        s = self.state
        ddist = (dist - s.dist) / self.dt
        dbear = wrap_angle(bearing - s.bearing) / self.dt
        lid = self.pool(lidar)
        dlid = (lid - s.lidar) / self.dt
        frame = torch.stack((dist, bearing, ddist, dbear), dim=2) * valid.unsqueeze(2)
        scan = torch.stack((lid, dlid), dim=2)
        if self.H == 1:
            goals, scans = frame.unsqueeze(2), scan.unsqueeze(2)
        else:
            goals = torch.cat((frame.unsqueeze(2), s.goals[:, :, :-1]), dim=2)
            scans = torch.cat((scan.unsqueeze(2), s.scan[:, :, :-1]), dim=2)
        self.state = ObserverState(dist, bearing, s.dist0, lid, goals, scans)

    def others(self, robot_valid: Tensor) -> tuple[Tensor, Tensor]:
        """``[B, R, H, R-1, 4, G]`` goal features of the other robots and their mask ``[B, R, R-1]``."""
        other = self.state.goals[:, self.perm]  # [B, R, R-1, H, 4, G]
        mask = robot_valid[:, self.perm]  # [B, R, R-1]
        other = other * mask.view(*mask.shape, 1, 1, 1)
        return other.transpose(2, 3), mask
