"""Signed distances from points to the world's shapes, shared by spawning, collisions and bounces.

All functions broadcast over a batch: points ``[B, P, 2]`` against shapes ``[B, K, ...]`` give
``[B, P, K]``. A negative distance means the point is inside the shape.
"""

from __future__ import annotations

import torch
from torch import Tensor


def circle_sdf(p: Tensor, center: Tensor, radius: Tensor) -> tuple[Tensor, Tensor]:
    """Signed distance ``[B, P, K]`` from points to circle surfaces and the outward normal ``[B, P, K, 2]``."""
    d = p.unsqueeze(2) - center.unsqueeze(1)
    norm = d.norm(dim=-1)
    normal = d / norm.clamp_min(1e-9).unsqueeze(-1)
    return norm - radius.unsqueeze(1), normal


def box_sdf(p: Tensor, center: Tensor, half: Tensor, yaw: Tensor) -> tuple[Tensor, Tensor]:
    """Signed distance ``[B, P, K]`` from points to oriented boxes, and the outward normal."""
    c, s = torch.cos(yaw).unsqueeze(1), torch.sin(yaw).unsqueeze(1)  # [B, 1, K]
    d = p.unsqueeze(2) - center.unsqueeze(1)  # [B, P, K, 2]
    lx, ly = d[..., 0] * c + d[..., 1] * s, d[..., 1] * c - d[..., 0] * s  # box frame
    qx, qy = lx.abs() - half[..., 0].unsqueeze(1), ly.abs() - half[..., 1].unsqueeze(1)
    ox, oy = qx.clamp_min(0), qy.clamp_min(0)
    outside = torch.sqrt(ox * ox + oy * oy)
    inside = torch.maximum(qx, qy).clamp_max(0)
    sdf = outside + inside
    # Normal in the box frame: towards the nearest face (inside) or the nearest point (outside).
    is_out = outside > 0
    nx = torch.where(is_out, ox, (qx >= qy).float()) * torch.sign(lx)
    ny = torch.where(is_out, oy, (qy > qx).float()) * torch.sign(ly)
    nn = torch.sqrt(nx * nx + ny * ny).clamp_min(1e-9)
    nx, ny = nx / nn, ny / nn
    normal = torch.stack((nx * c - ny * s, nx * s + ny * c), dim=-1)
    return sdf, normal


def wall_gap(p: Tensor, size: Tensor) -> Tensor:
    """Distance ``[B, P]`` from points to the nearest wall of the arena ``[0, size]^2``."""
    side = size.view(-1, 1)
    return torch.minimum(torch.minimum(p[..., 0], p[..., 1]), torch.minimum(side - p[..., 0], side - p[..., 1]))


def masked_min(x: Tensor, mask: Tensor, dim: int = -1) -> Tensor:
    """``x.amin(dim)`` over entries where ``mask`` holds; ``+inf`` where none does."""
    x = torch.where(mask, x, torch.inf)
    if x.shape[dim] == 0:
        shape = list(x.shape)
        del shape[dim]
        return x.new_full(shape, torch.inf)
    return x.amin(dim=dim)
