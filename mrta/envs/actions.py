"""The action space: two categorical bins per robot, ``("agents", "action", "linear")`` and
``("agents", "action", "angular")``, the velocities they command (``bin_speeds``), and the
checked commands of a step's input (``commands``)."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase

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


def commands(tensordict: TensorDictBase, spec: ScenarioSpec, shape: tuple[int, ...],
             device: torch.device) -> tuple[torch.Tensor, torch.Tensor]:
    """Linear and angular velocity commands ``shape`` (``[B, R]``) of a step's input: the two
    action indices through ``bin_speeds``, or ``TWIST_KEY`` clipped to the speed limits where
    the input holds it. A clear ``ValueError`` for a wrong dtype, shape or range."""
    out = []
    for key in ACTION_KEYS:
        index = tensordict.get(key)
        if index.dtype.is_floating_point or index.dtype == torch.bool:
            raise ValueError(f"{key} must hold integer bin indices, got dtype {index.dtype}")
        if tuple(index.shape) != shape:
            raise ValueError(f"{key} must have shape {list(shape)}, got {list(index.shape)}")
        out.append(index)
    lin, ang = out
    twist = tensordict.get(TWIST_KEY, None)
    if twist is not None:  # continuous commands (baselines measuring what the bins cost)
        r = spec.robots
        rev = r.max_linear_speed if r.max_reverse_speed is None else r.max_reverse_speed
        twist = twist.to(device, torch.float32)
        if tuple(twist.shape) != (*shape, 2):
            raise ValueError(f"{TWIST_KEY} must have shape {[*shape, 2]}, got {list(twist.shape)}")
        return (twist[..., 0].clamp(-rev, r.max_linear_speed),
                twist[..., 1].clamp(-r.max_angular_speed, r.max_angular_speed))
    if bool(((lin < 0) | (lin >= ACTION_BINS) | (ang < 0) | (ang >= ACTION_BINS)).any()):  # one sync
        for key, index in zip(ACTION_KEYS, out, strict=True):
            lo, hi = int(index.min()), int(index.max())
            if lo < 0 or hi >= ACTION_BINS:
                raise ValueError(f"{key} must be in [0, {ACTION_BINS - 1}], got values in [{lo}, {hi}]")
    return bin_speeds(spec, lin, ang)


def monitor_speed(v: torch.Tensor, omega: torch.Tensor, ranges: torch.Tensor, angles: torch.Tensor,
                  radius: float, stop_distance: float, dt: float) -> torch.Tensor:
    """The collision monitor: linear commands ``v`` ``[B, R]`` capped so that, moving straight
    along the heading turned by half the step's turn ``omega * dt``, the robot's disc grown by
    ``stop_distance`` touches none of its lidar returns ``ranges`` ``[B, R, L]`` (bearings
    ``angles`` ``[L]`` in the robot frame) within ``dt``. Returns in the disc already stop it;
    readings of 0 (an inactive robot) are ignored; turning is never limited (the disc turns in
    place). Backwards commands are checked against the returns behind."""
    phi = angles - (0.5 * dt) * omega.unsqueeze(-1)  # [B, R, L] bearings from the mid-step heading
    sign = torch.where(v < 0, -1.0, 1.0).unsqueeze(-1)
    ahead, side = sign * ranges * phi.cos(), ranges * phi.sin()
    rho = radius + stop_distance
    in_path = (ahead > 0) & (side.abs() < rho)
    travel = torch.where(in_path, ahead - (rho * rho - side * side).clamp_min(0).sqrt(), torch.inf).amin(-1)
    limit = travel.clamp_min(0) / dt
    return torch.where(v < 0, torch.maximum(v, -limit), torch.minimum(v, limit))


def held_goal_speed(v: torch.Tensor, omega: torch.Tensor, dist: torch.Tensor, bearing: torch.Tensor,
                    owner: torch.Tensor, tolerance: float, margin: float, dt: float) -> torch.Tensor:
    """The held-goal keep-out: linear commands ``v`` ``[B, R]`` capped, by ``monitor_speed``'s
    rule, so that no robot's centre comes within ``tolerance + margin`` of a goal that another
    robot holds (``owner`` ``[B, G]``, -1: free), from the robots' distances ``dist`` and bearings
    ``bearing`` ``[B, R, G]`` (robot frame) to the goals. A robot already within ``tolerance`` of
    such a goal is not held back by it, so it can drive out."""
    R = v.shape[-1]
    slot = torch.arange(R, device=v.device).view(1, R, 1)
    held = (owner.unsqueeze(1) >= 0) & (owner.unsqueeze(1) != slot) & (dist > tolerance)
    return monitor_speed(v, omega, torch.where(held, dist, 0.0), bearing, tolerance, margin, dt)
