"""Vectorized 2-D lidar: exact ray casting against circles, oriented boxes and the arena walls.

Each shape is moved into the robot frame once per robot-shape pair, so the per-beam work is
a few multiply-adds with fixed beam directions and one square root. The loop over shapes is
a Python loop on purpose: every iteration works on ``[B, R, N]`` tensors and folds into a
running minimum, so ``torch.compile`` fuses the whole cast into one kernel and no
``[B, R, K, N]`` temporary ever reaches memory (measured 1.5-2x faster than the broadcast
form on the 2-core CPU, see ``benchmarks/RESULTS.md``).
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

_EPS = 1e-9


def beam_angles(num_beams: int, *, device: torch.device | str = "cpu") -> Tensor:
    """Beam bearings in the robot frame, counter-clockwise from straight ahead, over 360 deg."""
    return torch.arange(num_beams, device=device, dtype=torch.float32) * (2 * math.pi / num_beams)


def _safe(x: Tensor) -> Tensor:
    """``x`` kept away from zero with its sign, so ``1 / x`` is a large finite number."""
    return torch.where(x.abs() < _EPS, _EPS, x)


def cast_rays(
    origin: Tensor,
    yaw: Tensor,
    circle_center: Tensor,
    circle_radius: Tensor,
    circle_visible: Tensor,
    box_center: Tensor,
    box_half: Tensor,
    box_yaw: Tensor,
    box_visible: Tensor,
    arena_size: Tensor,
    beam_cos: Tensor,
    beam_sin: Tensor,
    range_max: float,
) -> Tensor:
    """Distance along every beam of every robot to the nearest surface.

    Args:
        origin: ``[B, R, 2]`` lidar positions (the robot centres).
        yaw: ``[B, R]`` robot headings.
        circle_center, circle_radius: ``[B, K, 2]`` and ``[B, K]`` circles (static and moving
            obstacles, robots).
        circle_visible: ``[B, R, K]`` whether robot ``r`` sees circle ``k`` (False for the robot
            itself and for inactive slots).
        box_center, box_half, box_yaw: ``[B, S, 2]``, ``[B, S, 2]``, ``[B, S]`` oriented boxes.
        box_visible: ``[B, S]`` active boxes.
        arena_size: ``[B]`` side ``L`` of the square arena ``[0, L]^2``; its walls bound every beam.
        beam_cos, beam_sin: ``[N]`` beam directions in the robot frame.
        range_max: readings are clipped to this range.

    Returns:
        ``[B, R, N]`` distances in ``[0, range_max]``; 0 when the origin is inside a shape.
    """
    cy, sy = torch.cos(yaw).unsqueeze(-1), torch.sin(yaw).unsqueeze(-1)  # [B, R, 1]
    px, py = origin[..., 0:1], origin[..., 1:2]
    out = torch.full_like(px.expand(-1, -1, beam_cos.shape[0]), range_max)

    for k in range(circle_center.shape[1]):
        dx = circle_center[:, None, k, 0:1] - px
        dy = circle_center[:, None, k, 1:2] - py
        cx, cyr = dx * cy + dy * sy, dy * cy - dx * sy  # centre in the robot frame, [B, R, 1]
        c2 = cx * cx + cyr * cyr
        r2 = circle_radius[:, None, k : k + 1].square()
        b = cx * beam_cos + cyr * beam_sin  # projection of the centre on each beam
        disc = b * b - c2 + r2
        inside = c2 < r2
        hit = circle_visible[:, :, k : k + 1] & (((disc >= 0) & (b > 0)) | inside)
        t = torch.where(inside, 0.0, b - disc.clamp_min(0).sqrt())
        out = torch.where(hit, torch.minimum(out, t), out)

    for s in range(box_center.shape[1]):
        ox0 = px - box_center[:, None, s, 0:1]
        oy0 = py - box_center[:, None, s, 1:2]
        yb = box_yaw[:, None, s : s + 1]
        cb, sb = torch.cos(yb), torch.sin(yb)
        ox, oy = ox0 * cb + oy0 * sb, oy0 * cb - ox0 * sb  # origin in the box frame
        rel = yaw.unsqueeze(-1) - yb
        cr, sr = torch.cos(rel), torch.sin(rel)
        ix = 1.0 / _safe(cr * beam_cos - sr * beam_sin)  # beam direction in the box frame
        iy = 1.0 / _safe(sr * beam_cos + cr * beam_sin)
        hx, hy = box_half[:, None, s, 0:1], box_half[:, None, s, 1:2]
        tx1, tx2 = (-hx - ox) * ix, (hx - ox) * ix
        ty1, ty2 = (-hy - oy) * iy, (hy - oy) * iy
        t_near = torch.maximum(torch.minimum(tx1, tx2), torch.minimum(ty1, ty2)).clamp_min(0)
        t_far = torch.minimum(torch.maximum(tx1, tx2), torch.maximum(ty1, ty2))
        hit = box_visible[:, None, s : s + 1] & (t_far >= t_near)
        out = torch.where(hit, torch.minimum(out, t_near), out)

    wx = cy * beam_cos - sy * beam_sin  # beam directions in the world frame, [B, R, N]
    wy = sy * beam_cos + cy * beam_sin
    side = arena_size.view(-1, 1, 1)
    t_wx = (torch.where(wx > 0, side - px, -px) / _safe(wx)).abs()
    t_wy = (torch.where(wy > 0, side - py, -py) / _safe(wy)).abs()
    return torch.minimum(out, torch.minimum(t_wx, t_wy)).clamp(0.0, range_max)
