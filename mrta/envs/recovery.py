"""Stall recovery: a robot that has stopped making way turns in place for a while.

A deterministic policy can dither in front of an obstacle (turning left, then right, then left,
linear speed zero) or keep asking for a speed the collision monitor refuses, until the episode
times out. A navigation stack's recovery behaviour breaks that: when a driving robot has stayed
within ``STALL_RADIUS`` of one point for ``STALL_SECONDS`` of the policy's commands, it turns in
place for ``seconds`` at half its top turn rate towards the side of its scan with more room (the
summed readings of the left half against the right), then the policy drives again, for at least
``STALL_SECONDS`` before another turn. Turning in place moves no disc, so
the collision monitor and the mover shield after it still judge every command.

Its inputs are what a robot has: its own position (odometry) and its scan.
"""

from __future__ import annotations

import torch
from torch import Tensor

STALL_SECONDS = 2.0
"""How long a driving robot must stay within ``STALL_RADIUS`` of one point to count as stalled."""
STALL_RADIUS = 0.02
"""Metres a robot must move from where it was to count as making way."""


def open_side(ranges: Tensor) -> Tensor:
    """``+1`` (turn left, counter-clockwise) where the left half of each scan ``ranges``
    ``[..., L]`` (bearings counter-clockwise from straight ahead) sums to at least its right half,
    else ``-1``; the readings straight ahead and straight behind count for neither side."""
    n = ranges.shape[-1]
    left, right = ranges[..., 1 : n // 2].sum(-1), ranges[..., n // 2 + 1 :].sum(-1)
    return torch.where(left >= right, 1.0, -1.0)


class StallRecovery:
    """Per-robot stall detection and the in-place turn of ``B`` arenas of ``R`` robots.

    Args:
        seconds: how long a recovery turn lasts.
        turn_rate: its angular speed (rad/s), half the robot's top rate in the environment.
        dt: the control period (s).
    """

    def __init__(self, num_envs: int, robots: int, *, seconds: float, turn_rate: float, dt: float,
                 device: torch.device | str) -> None:
        self.turn_rate = float(turn_rate)
        self.wait = max(1, round(STALL_SECONDS / dt))
        self.turn = max(1, round(seconds / dt))
        self.anchor = torch.zeros(num_envs, robots, 2, device=device)
        """``[B, R, 2]`` where each robot was when it last made way."""
        self.still = torch.zeros(num_envs, robots, dtype=torch.long, device=device)
        """``[B, R]`` control steps since then."""
        self.left = torch.zeros(num_envs, robots, dtype=torch.long, device=device)
        """``[B, R]`` control steps of the current recovery turn still to go (0: none)."""
        self.direction = torch.zeros(num_envs, robots, device=device)
        """``[B, R]`` the turn's sign (+1 counter-clockwise)."""

    def reset(self, idx: Tensor, pos: Tensor) -> None:
        """Start arenas ``idx`` afresh with their robots at ``pos`` ``[n, R, 2]``."""
        self.anchor = self.anchor.index_copy(0, idx, pos)
        self.still = self.still.index_fill(0, idx, 0)
        self.left = self.left.index_fill(0, idx, 0)

    def __call__(self, v: Tensor, w: Tensor, pos: Tensor, driving: Tensor, ranges: Tensor) -> tuple[Tensor, Tensor]:
        """The commands ``v``, ``w`` ``[B, R]`` of robots at ``pos`` ``[B, R, 2]`` after this
        step's recovery: unchanged for robots making way or not ``driving``; ``(0, +-turn_rate)``
        for those in a recovery turn, which starts once a driving robot has stalled (see the
        module), in the direction of the more open half of its scan ``ranges`` ``[B, R, L]``."""
        moved = (pos - self.anchor).norm(dim=-1) > STALL_RADIUS
        self.anchor = torch.where(moved.unsqueeze(-1), pos, self.anchor)
        still = torch.where(moved, 0, self.still + 1)
        start = driving & (still >= self.wait) & (self.left == 0)
        self.direction = torch.where(start, open_side(ranges), self.direction)
        left = torch.where(start, self.turn, self.left)
        turning = (left > 0) & driving
        self.still = torch.where(turning, 0, still)  # the stall clock runs while the policy drives
        self.left = (left - 1).clamp_min(0)
        v = torch.where(turning, 0.0, v)
        w = torch.where(turning, self.direction * self.turn_rate, w)
        return v, w
