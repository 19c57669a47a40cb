"""Vectorized 2-D lidar: exact ray casting against circles, oriented boxes and the arena walls.

Two phases. ``pair_terms`` moves every shape into every robot's frame once per robot-shape
pair (``[B, R, K]`` work, sines and cosines included). ``beam_kernel`` then only multiplies
fixed beam directions by those numbers: a few multiply-adds and one square root per beam and
shape. Its loop over shapes is a Python loop on purpose: every iteration works on ``[B, R, N]``
tensors and folds into a running minimum, so ``torch.compile`` fuses the whole kernel and no
``[B, R, K, N]`` temporary reaches memory. Keeping the pair terms out of the compiled kernel
stops inductor from re-evaluating their trigonometry for every beam.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
from torch import Tensor

_EPS = 1e-9


def beam_angles(num_beams: int, *, device: torch.device | str = "cpu") -> Tensor:
    """Beam bearings in the robot frame, counter-clockwise from straight ahead, over 360 deg."""
    return torch.arange(num_beams, device=device, dtype=torch.float32) * (2 * math.pi / num_beams)


def _safe(x: Tensor) -> Tensor:
    """``x`` kept away from zero with its sign, so ``1 / x`` is a large finite number."""
    return torch.where(x.abs() < _EPS, _EPS, x)


class PairTerms(NamedTuple):
    """Per robot-shape quantities of ``pair_terms`` (``[B, R, ...]``)."""

    cy: Tensor
    """cos of each robot's yaw ``[B, R, 1]``."""
    sy: Tensor
    """sin of each robot's yaw."""
    cx: Tensor
    """``[B, R, K]`` circle centres along the robot's heading."""
    cyr: Tensor
    """``[B, R, K]`` circle centres across it."""
    q: Tensor
    """``[B, R, K]`` ``|c|^2 - r^2``: negative inside a circle."""
    ox: Tensor
    """``[B, R, S]`` the robot in each box frame (x)."""
    oy: Tensor
    """``[B, R, S]`` (y)."""
    rel_cos: Tensor
    """``[B, R, S]`` the rotation from the robot into each box frame (cos)."""
    rel_sin: Tensor
    """(sin)."""


class Beams(NamedTuple):
    """The beam directions in the robot frame, and the readings' range."""

    cos: Tensor
    """``[N]``."""
    sin: Tensor
    """``[N]``."""
    range_min: float
    range_max: float
    antipodal: bool = False
    """Beam ``k + N / 2`` is exactly the negation of beam ``k`` (``N`` even): the kernel then
    evaluates half the beams (``Beams.full_circle`` builds such beams)."""

    @classmethod
    def full_circle(cls, num_beams: int, range_min: float, range_max: float, *, device: torch.device | str = "cpu") -> Beams:
        """``num_beams`` beams at ``beam_angles``. For an even count the second half is the exact
        negation of the first, which equals its own angles' cos and sin up to float32 rounding."""
        ang = beam_angles(num_beams, device=device)
        if num_beams % 2:
            return cls(torch.cos(ang), torch.sin(ang), range_min, range_max)
        c, s = torch.cos(ang[: num_beams // 2]), torch.sin(ang[: num_beams // 2])
        return cls(torch.cat((c, -c)), torch.cat((s, -s)), range_min, range_max, antipodal=True)


def pair_terms(
    origin: Tensor,
    yaw: Tensor,
    circle_center: Tensor,
    circle_radius: Tensor,
    box_center: Tensor,
    box_yaw: Tensor,
) -> PairTerms:
    """Per robot-shape quantities: circle centres in the robot frame and ``|c|^2 - r^2``
    (``[B, R, K]``), the robot in each box frame and the beam rotation into it (``[B, R, S]``)."""
    cy, sy = torch.cos(yaw).unsqueeze(-1), torch.sin(yaw).unsqueeze(-1)
    d = circle_center.unsqueeze(1) - origin.unsqueeze(2)  # [B, R, K, 2]
    cx = d[..., 0] * cy + d[..., 1] * sy
    cyr = d[..., 1] * cy - d[..., 0] * sy
    q = cx * cx + cyr * cyr - circle_radius.square().unsqueeze(1)
    ob = origin.unsqueeze(2) - box_center.unsqueeze(1)  # [B, R, S, 2]
    cb, sb = torch.cos(box_yaw).unsqueeze(1), torch.sin(box_yaw).unsqueeze(1)
    ox = ob[..., 0] * cb + ob[..., 1] * sb
    oy = ob[..., 1] * cb - ob[..., 0] * sb
    rel = yaw.unsqueeze(-1) - box_yaw.unsqueeze(1)
    return PairTerms(cy, sy, cx, cyr, q, ox, oy, torch.cos(rel), torch.sin(rel))


def beam_kernel(
    origin: Tensor,
    terms: PairTerms,
    circle_visible: Tensor,
    box_half: Tensor,
    box_visible: Tensor,
    robot_active: Tensor,
    arena_size: Tensor,
    beams: Beams,
) -> Tensor:
    """Ranges ``[B, R, N]`` from the pair terms; see ``cast_rays`` for the meaning.

    With ``beams.antipodal`` it evaluates only the first half of the beams: a beam and its
    opposite lie on one line through the robot, so the numbers of beam ``k`` also give the range
    along beam ``k + N / 2``. Those reversed readings are the expressions a forward evaluation of
    the negated direction computes, rearranged only by exact float identities (negation commutes
    with rounding), so the scan equals a forward evaluation of every beam.
    """
    cy, sy, cx, cyr, q, ox, oy, rel_cos, rel_sin = terms
    beam_cos, beam_sin, range_min, range_max, antipodal = beams
    if antipodal:
        half = beam_cos.shape[0] // 2
        beam_cos, beam_sin = beam_cos[:half], beam_sin[:half]
    px, py = origin[..., 0:1], origin[..., 1:2]
    fwd = torch.full_like(px.expand(-1, -1, beam_cos.shape[0]), range_max)  # along d
    rev = torch.full_like(fwd, range_max) if antipodal else None  # along -d
    for k in range(cx.shape[2]):
        b = cx[:, :, k : k + 1] * beam_cos + cyr[:, :, k : k + 1] * beam_sin  # centre on the beam (-b on -d)
        qk = q[:, :, k : k + 1]
        disc = b * b - qk  # the same on -d
        inside = qk < 0
        seen, crosses = circle_visible[:, :, k : k + 1], disc >= 0
        root = disc.clamp_min(0).sqrt()
        t = torch.where(inside, 0.0, b - root)
        fwd = torch.where(seen & ((crosses & (b > 0)) | inside), torch.minimum(fwd, t), fwd)
        if antipodal:
            t = torch.where(inside, 0.0, -b - root)
            rev = torch.where(seen & ((crosses & (b < 0)) | inside), torch.minimum(rev, t), rev)
    for s in range(ox.shape[2]):
        # Slab test in the box frame, written with one division per beam: the beam direction
        # (dx, dy) enters slab x at nx / |dx| and leaves it at fx / |dx| (same for y), and the
        # comparisons between those times are cross-multiplied, so no reciprocal is read twice
        # and inductor keeps every intermediate in registers (benchmarks/RESULTS.md). On -d the
        # robot's box coordinates flip sign, so slab x is entered at -fx / |dx| and left at -nx / |dx|.
        c, sn = rel_cos[:, :, s : s + 1], rel_sin[:, :, s : s + 1]
        dx = c * beam_cos - sn * beam_sin
        dy = sn * beam_cos + c * beam_sin
        adx, ady = dx.abs(), dy.abs()
        o_x = torch.where(dx < 0, -ox[:, :, s : s + 1], ox[:, :, s : s + 1])  # the slab entered first is at -h
        o_y = torch.where(dy < 0, -oy[:, :, s : s + 1], oy[:, :, s : s + 1])
        hx, hy = box_half[:, None, s, 0:1], box_half[:, None, s, 1:2]
        nx, fx = -hx - o_x, hx - o_x
        ny, fy = -hy - o_y, hy - o_y
        nx_y, ny_x, fx_y, fy_x = nx * ady, ny * adx, fx * ady, fy * adx  # the slab times, times |dx| |dy|
        line = (fx_y >= ny_x) & (fy_x >= nx_y) & box_visible[:, None, s : s + 1]  # the line crosses the box
        x_later = nx_y >= ny_x  # the x slab is entered last
        num = torch.where(x_later, nx, ny).clamp_min(0)
        den = torch.where(x_later, adx, ady).clamp_min(_EPS)
        fwd = torch.where(line & (fx >= 0) & (fy >= 0), torch.minimum(fwd, num / den), fwd)
        if antipodal:
            x_later = fx_y <= fy_x
            num = torch.where(x_later, -fx, -fy).clamp_min(0)
            den = torch.where(x_later, adx, ady).clamp_min(_EPS)
            rev = torch.where(line & (nx <= 0) & (ny <= 0), torch.minimum(rev, num / den), rev)
    wx = cy * beam_cos - sy * beam_sin  # beam directions in the world frame
    wy = sy * beam_cos + cy * beam_sin
    side = arena_size.view(-1, 1, 1)
    safe_x, safe_y = _safe(wx), _safe(wy)
    active = robot_active.unsqueeze(-1)

    def finish(ranges: Tensor, far_x: Tensor, far_y: Tensor) -> Tensor:
        """``ranges`` bounded by the walls (``far_*``: towards ``x = L``, ``y = L``), clipped."""
        walls = torch.minimum((torch.where(far_x, side - px, -px) / safe_x).abs(), (torch.where(far_y, side - py, -py) / safe_y).abs())
        return torch.where(active, torch.minimum(ranges, walls).clamp(range_min, range_max), 0.0)

    if not antipodal:
        return finish(fwd, wx > 0, wy > 0)
    return torch.cat((finish(fwd, wx > 0, wy > 0), finish(rev, wx < 0, wy < 0)), -1)


class Circles(NamedTuple):
    """The discs a lidar sees: static and moving obstacles and robots, each robot its own view."""

    center: Tensor
    """``[B, K, 2]``."""
    radius: Tensor
    """``[B, K]``."""
    visible: Tensor
    """``[B, R, K]`` whether robot ``r`` sees circle ``k`` (False for the robot itself and for
    inactive slots)."""


class Boxes(NamedTuple):
    """Oriented rectangles."""

    center: Tensor
    """``[B, S, 2]``."""
    half: Tensor
    """``[B, S, 2]`` half extents along the box's own axes."""
    yaw: Tensor
    """``[B, S]``."""
    visible: Tensor
    """``[B, S]`` active boxes."""


def cast_rays(
    origin: Tensor,
    yaw: Tensor,
    circles: Circles,
    boxes: Boxes,
    robot_active: Tensor,
    arena_size: Tensor,
    beams: Beams,
    kernel=beam_kernel,
) -> Tensor:
    """Distance along every beam of every robot to the nearest surface: ``[B, R, N]``, clipped
    to ``[beams.range_min, beams.range_max]`` (inside a shape reads ``range_min``), all zeros for
    an inactive robot.

    Args:
        origin: ``[B, R, 2]`` lidar positions (the robot centres).
        yaw: ``[B, R]`` robot headings.
        circles, boxes: the shapes; shapes are checked against ``origin``'s batch.
        robot_active: ``[B, R]``.
        arena_size: ``[B]`` side ``L`` of the square arena ``[0, L]^2``; its walls bound every beam.
        beams: the beam directions in the robot frame and the readings' range.
        kernel: ``beam_kernel`` or its compiled version.
    """
    B, R = yaw.shape
    K, S = circles.radius.shape[1], boxes.yaw.shape[1]
    for name, t, shape in (("origin", origin, (B, R, 2)), ("circles.center", circles.center, (B, K, 2)),
                           ("circles.visible", circles.visible, (B, R, K)), ("boxes.center", boxes.center, (B, S, 2)),
                           ("boxes.half", boxes.half, (B, S, 2)), ("boxes.visible", boxes.visible, (B, S)),
                           ("robot_active", robot_active, (B, R)), ("arena_size", arena_size, (B,))):
        if tuple(t.shape) != shape:
            raise ValueError(f"cast_rays: {name} has shape {tuple(t.shape)}, expected {shape}")
    terms = pair_terms(origin, yaw, circles.center, circles.radius, boxes.center, boxes.yaw)
    return kernel(origin, terms, circles.visible, boxes.half, boxes.visible, robot_active, arena_size, beams)
