"""The mover shield: a privileged safety filter between the policy and the robots.

Each step it rolls every acting robot's command forward over a short horizon, holding it
constant, against the moving obstacles extrapolated at their current velocities. A command
whose disc stays ``margin`` clear of every mover over the horizon passes unchanged; otherwise
the robot takes the candidate command (a fixed 5 x 5 grid of forward, stopped and reverse
speeds by left, straight and right turns, the policy's own command first) that keeps the
largest clearance from movers, static obstacles and walls over the same horizon.

It reads the true positions and velocities of the moving obstacles (like the privileged
classical baselines); on a real robot they would come from a tracker. It measures how many of
the collisions with moving obstacles a policy could have avoided by reacting to them.
"""

from __future__ import annotations

import torch
from torch import Tensor

from mrta.envs.geometry import masked_min
from mrta.envs.physics import MovingDiscs, StaticShapes, static_gap


def candidates(v_max: float, w_max: float, device: torch.device | str = "cpu") -> Tensor:
    """``[25, 2]`` (m/s, rad/s) commands the shield chooses from: linear speeds
    ``{-1, -1/2, 0, 1/2, 1} * v_max`` by angular ``{-1, -1/2, 0, 1/2, 1} * w_max``."""
    f = torch.tensor([-1.0, -0.5, 0.0, 0.5, 1.0], device=device)
    lin, ang = torch.meshgrid(f * v_max, f * w_max, indexing="ij")
    return torch.stack((lin.reshape(-1), ang.reshape(-1)), -1)


def paths(pos: Tensor, yaw: Tensor, v: Tensor, w: Tensor, steps: int, dt: float) -> Tensor:
    """``[N, K, T, 2]`` centres at the end of each of ``steps`` control periods of the robots at
    ``pos`` ``[N, 2]`` heading ``yaw`` ``[N]`` holding the commands ``v``, ``w`` ``[N, K]``."""
    t = torch.arange(steps, device=v.device, dtype=v.dtype)
    heading = yaw[:, None, None] + w.unsqueeze(-1) * (dt * (t + 0.5))  # [N, K, T], mid-period
    step = (v * dt).unsqueeze(-1)
    return pos[:, None, None, :] + torch.stack(((step * heading.cos()).cumsum(-1),
                                                 (step * heading.sin()).cumsum(-1)), -1)


def mover_clearance(p: Tensor, radius: float, movers: MovingDiscs, dt: float) -> Tensor:
    """``[N, K]`` smallest free distance from discs moving along ``p`` ``[N, K, T, 2]`` (see
    ``paths``) to the ``[N, M]`` movers going straight on at their current velocities."""
    t = torch.arange(1, p.shape[2] + 1, device=p.device, dtype=p.dtype)
    m = movers.pos.unsqueeze(1) + movers.vel.unsqueeze(1) * (dt * t).view(1, -1, 1, 1)  # [N, T, M, 2]
    gap = (p.unsqueeze(-2) - m.unsqueeze(1)).norm(dim=-1) - movers.r[:, None, None, :] - radius  # [N, K, T, M]
    return masked_min(gap, movers.active[:, None, None, :]).amin(-1)


def shield(v: Tensor, w: Tensor, pos: Tensor, yaw: Tensor, acting: Tensor, radius: float,
           movers: MovingDiscs, statics: StaticShapes, grid: Tensor, *, horizon: float, margin: float,
           dt: float) -> tuple[Tensor, Tensor]:
    """The commands ``v``, ``w`` ``[B, R]`` of the ``acting`` robots after the shield (see the
    module): unchanged where the robot's own command keeps ``margin`` from every mover for
    ``horizon`` seconds, else the clearest of the policy's command and ``grid`` ``[K, 2]``.
    The candidates are only rolled out for the robots that need them."""
    steps = max(1, round(horizon / dt))
    B, R = v.shape
    env = torch.arange(B, device=v.device).repeat_interleave(R)
    own = paths(pos.reshape(-1, 2), yaw.reshape(-1), v.reshape(-1, 1), w.reshape(-1, 1), steps, dt)
    own_movers = MovingDiscs(*(x[env] for x in movers))
    unsafe = acting.reshape(-1) & (mover_clearance(own, radius, own_movers, dt)[:, 0] < margin)
    idx = unsafe.nonzero().squeeze(-1)  # robots, flat over [B * R]
    if idx.numel() == 0:
        return v, w
    n, K = idx.numel(), grid.shape[0]
    cand_v = torch.cat((v.reshape(-1)[idx, None], grid[:, 0].expand(n, K)), -1)  # [n, 1 + K]
    cand_w = torch.cat((w.reshape(-1)[idx, None], grid[:, 1].expand(n, K)), -1)
    p = paths(pos.reshape(-1, 2)[idx], yaw.reshape(-1)[idx], cand_v, cand_w, steps, dt)  # [n, 1 + K, T, 2]
    to_movers = mover_clearance(p, radius, MovingDiscs(*(x[idx] for x in own_movers)), dt)
    shapes = StaticShapes(*(x[env[idx]] for x in statics))
    to_statics = static_gap(p.reshape(n, -1, 2), shapes).view(p.shape[:3]).amin(-1) - radius
    best = torch.minimum(to_movers, to_statics).argmax(-1, keepdim=True)  # ties: the policy's own first
    v = v.reshape(-1).index_put((idx,), cand_v.gather(-1, best).squeeze(-1)).view(B, R)
    w = w.reshape(-1).index_put((idx,), cand_w.gather(-1, best).squeeze(-1)).view(B, R)
    return v, w
