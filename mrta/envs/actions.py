"""The action space: two categorical bins per robot, ``("agents", "action", "linear")`` and
``("agents", "action", "angular")``, and the velocities they command (``bin_speeds``)."""

from __future__ import annotations

import torch

from mrta.envs.scenario import ScenarioSpec

ACTION_BINS = 17
ACTION_KEYS = (("agents", "action", "linear"), ("agents", "action", "angular"))
TWIST_KEY = ("agents", "twist")
"""Optional ``[B, R, 2]`` (m/s, rad/s) commands that replace the bins when a step's input holds
them, clipped to the speed limits: for classical baselines, to measure what the 17 bins cost.
Not part of the action spec; the learned policy always acts through the bins."""


def action_to_unit(index: torch.Tensor, bins: int = ACTION_BINS) -> torch.Tensor:
    """Category ``0..bins-1`` to ``[-1, 1]`` (the paper's discretisation; the middle bin is 0)."""
    return index.to(torch.float32) * (2.0 / (bins - 1)) - 1.0


def bin_speeds(spec: ScenarioSpec, linear: torch.Tensor, angular: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Linear (m/s) and angular (rad/s) velocity of the action bins ``linear``, ``angular``:
    angular bins span ``[-max_angular_speed, max_angular_speed]``, linear bins span
    ``[-max_reverse_speed, max_linear_speed]`` evenly (by default the paper's ``[-1, 1]`` times
    the speed limit, middle bin 0)."""
    r = spec.robots
    fwd = r.max_linear_speed
    rev = fwd if r.max_reverse_speed is None else r.max_reverse_speed
    return 0.5 * (fwd + rev) * action_to_unit(linear) + 0.5 * (fwd - rev), action_to_unit(angular) * r.max_angular_speed
