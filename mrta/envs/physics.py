"""One integration sub-step of the world as a pure function of tensors.

Kept free of ``self`` and Python-side state so ``torch.compile`` can fuse the whole sub-step
(unicycle motion, moving-obstacle bounces, contact tests) into a few kernels; the world calls
the compiled version when ``sim.compile`` is on and the same function eagerly otherwise.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import Tensor

from mrta.envs.geometry import box_sdf, circle_sdf, masked_min, wall_gap


class StaticShapes(NamedTuple):
    """An arena's static obstacles and size, batched (``[B, S, ...]`` boxes, ``[B, C, ...]``
    cylinders, ``[B]`` sizes): one argument instead of eight that a swap would silently mix."""

    box_pos: Tensor
    box_half: Tensor
    box_yaw: Tensor
    box_active: Tensor
    circ_pos: Tensor
    circ_r: Tensor
    circ_active: Tensor
    arena_size: Tensor


class MovingDiscs(NamedTuple):
    """The moving cylinders, batched (``[B, M, ...]``)."""

    pos: Tensor
    vel: Tensor
    r: Tensor
    active: Tensor
    target: Tensor
    """Waypoints (``motion: waypoints``)."""


def static_gap(
    p: Tensor,
    statics: StaticShapes,
) -> Tensor:
    """Free distance ``[B, P]`` from points to the nearest static obstacle or wall."""
    st = statics
    g_box = masked_min(box_sdf(p, st.box_pos, st.box_half, st.box_yaw)[0], st.box_active.unsqueeze(1))
    g_circ = masked_min(circle_sdf(p, st.circ_pos, st.circ_r)[0], st.circ_active.unsqueeze(1))
    return torch.minimum(torch.minimum(g_box, g_circ), wall_gap(p, st.arena_size))


def move_obstacles(
    movers: MovingDiscs,
    fresh_target: Tensor,
    parked_pos: Tensor,
    parked: Tensor,
    robot_radius: float,
    statics: StaticShapes,
    dt: float,
    waypoints: bool,
) -> tuple[Tensor, Tensor, Tensor]:
    """Advance the moving cylinders by ``dt``: reflected by the nearest contact (static shapes,
    parked robots ``parked_pos`` where ``parked``, each other) and by the walls; with
    ``waypoints`` they head for their target and take ``fresh_target`` on arrival or contact.

    Shared by both backends: the pymunk world moves its kinematic bodies along these paths.
    Returns them moved (radii and activity unchanged).
    """
    mov_pos, mov_vel, mov_r, mov_active, mov_target = movers
    if mov_pos.shape[1] == 0:
        return movers
    M = mov_pos.shape[1]
    act = mov_active.unsqueeze(-1)
    if waypoints:
        speed = mov_vel.norm(dim=-1, keepdim=True)
        to = mov_target - mov_pos
        mov_vel = to / to.norm(dim=-1, keepdim=True).clamp_min(1e-6) * speed
    pos = mov_pos + mov_vel * dt * act
    st = statics
    sdf_b, n_b = box_sdf(pos, st.box_pos, st.box_half, st.box_yaw)
    sdf_c, n_c = circle_sdf(pos, st.circ_pos, st.circ_r)
    sdf_r, n_r = circle_sdf(pos, parked_pos, torch.full_like(parked_pos[..., 0], robot_radius))
    sdf_m, n_m = circle_sdf(pos, mov_pos, mov_r)
    not_self = ~torch.eye(M, dtype=torch.bool, device=pos.device)
    sdf = torch.cat((
        torch.where(st.box_active.unsqueeze(1), sdf_b, torch.inf),
        torch.where(st.circ_active.unsqueeze(1), sdf_c, torch.inf),
        torch.where(parked.unsqueeze(1), sdf_r, torch.inf),
        torch.where(mov_active.unsqueeze(1) & not_self, sdf_m, torch.inf),
    ), dim=2) - mov_r.unsqueeze(-1)
    normals = torch.cat((n_b, n_c, n_r, n_m), dim=2)
    k = sdf.argmin(dim=2, keepdim=True)
    depth = sdf.gather(2, k).squeeze(2)  # [B, M]
    normal = normals.gather(2, k.unsqueeze(-1).expand(-1, -1, 1, 2)).squeeze(2)
    touch = (depth < 0) & mov_active
    vn = (mov_vel * normal).sum(-1, keepdim=True)
    vel = torch.where(touch.unsqueeze(-1) & (vn < 0), mov_vel - 2 * vn * normal, mov_vel)
    pos = torch.where(touch.unsqueeze(-1), pos - depth.clamp_max(0).unsqueeze(-1) * normal, pos)
    lo = mov_r.unsqueeze(-1)
    hi = st.arena_size.view(-1, 1, 1) - lo
    vel = torch.where(pos < lo, vel.abs(), torch.where(pos > hi, -vel.abs(), vel))
    wall = ((pos < lo) | (pos > hi)).any(-1)
    pos = torch.minimum(torch.maximum(pos, lo), hi)
    if waypoints:
        renew = (((mov_target - pos).norm(dim=-1) < 0.1) | touch | wall) & mov_active
        mov_target = torch.where(renew.unsqueeze(-1), fresh_target, mov_target)
    return MovingDiscs(torch.where(act, pos, mov_pos), vel, mov_r, mov_active, mov_target)


def robot_hits(
    robot_pos: Tensor,
    robot_active: Tensor,
    robot_radius: float,
    movers: MovingDiscs,
    statics: StaticShapes,
) -> Tensor:
    """``[B, R]`` robots overlapping a wall, a static or moving obstacle or another active robot."""
    gap = static_gap(robot_pos, statics)
    dm = masked_min(circle_sdf(robot_pos, movers.pos, movers.r)[0], movers.active.unsqueeze(1))
    dr = (robot_pos.unsqueeze(2) - robot_pos.unsqueeze(1)).norm(dim=-1)
    R = robot_pos.shape[1]
    others = robot_active.unsqueeze(1) & ~torch.eye(R, dtype=torch.bool, device=dr.device)
    drr = masked_min(dr, others) - robot_radius
    return torch.minimum(torch.minimum(gap, dm), drr) < robot_radius


CONTACT_CAUSES = ("none", "robot", "moving_obstacle", "static_obstacle", "wall")
"""``collision_cause`` codes: what a colliding robot touched (0: no collision)."""


def kind_gaps(
    p: Tensor,
    robot_pos: Tensor,
    robot_active: Tensor,
    robot_radius: float,
    movers: MovingDiscs,
    statics: StaticShapes,
) -> Tensor:
    """``[B, R, 4]`` free distance from a robot disc centred at ``p[:, r]`` to the nearest other
    robot, moving obstacle, static obstacle and wall (the order of ``CONTACT_CAUSES[1:]``)."""
    R = p.shape[1]
    others = robot_active.unsqueeze(1) & ~torch.eye(R, dtype=torch.bool, device=p.device)
    d_robot = masked_min((p.unsqueeze(2) - robot_pos.unsqueeze(1)).norm(dim=-1), others) - 2 * robot_radius
    d_mov = masked_min(circle_sdf(p, movers.pos, movers.r)[0], movers.active.unsqueeze(1)) - robot_radius
    st = statics
    g_box = masked_min(box_sdf(p, st.box_pos, st.box_half, st.box_yaw)[0], st.box_active.unsqueeze(1))
    g_circ = masked_min(circle_sdf(p, st.circ_pos, st.circ_r)[0], st.circ_active.unsqueeze(1))
    d_static = torch.minimum(g_box, g_circ) - robot_radius
    return torch.stack((d_robot, d_mov, d_static, wall_gap(p, st.arena_size) - robot_radius), dim=-1)


def contact_causes(
    robot_pos: Tensor, robot_yaw: Tensor, v: Tensor, collided: Tensor, robot_active: Tensor, robot_radius: float,
    movers: MovingDiscs, statics: StaticShapes,
) -> tuple[Tensor, Tensor]:
    """What each robot in ``collided`` (``[B, R]``) touched and whether it was struck.

    Returns ``[B, R]`` codes into ``CONTACT_CAUSES`` (the nearest kind of thing; 0 where no
    collision) and ``[B, R]`` ``struck``: the robot's own commanded motion ``v`` (signed, along
    its heading) did not close the gap to what it touched, i.e. it stood still or moved away
    and was hit; otherwise it drove into it.
    """
    args = (robot_pos, robot_active, robot_radius, movers, statics)
    gaps = kind_gaps(robot_pos, *args)
    kind = gaps.argmin(-1, keepdim=True)  # [B, R, 1]
    step = 1e-3 * torch.sign(v).unsqueeze(-1) * torch.stack((robot_yaw.cos(), robot_yaw.sin()), -1)
    ahead = kind_gaps(robot_pos + step, *args).gather(-1, kind)
    closing = ahead < gaps.gather(-1, kind) - 1e-7
    cause = torch.where(collided, kind.squeeze(-1) + 1, 0)
    return cause, collided & ~closing.squeeze(-1)


def substep(
    robot_pos: Tensor,
    robot_yaw: Tensor,
    *,
    v: Tensor,
    w: Tensor,
    moving: Tensor,
    robot_active: Tensor,
    robot_done: Tensor,
    robot_radius: float,
    movers: MovingDiscs,
    fresh_target: Tensor,
    statics: StaticShapes,
    dt: float,
    waypoints: bool,
) -> tuple[Tensor, Tensor, MovingDiscs, Tensor]:
    """Advance robots (``[B, R]`` commands ``v``, ``w`` where ``moving``) and moving obstacles by ``dt``.

    Returns the new robot positions and headings, the moved obstacles, and ``[B, R]`` which
    robots touch a wall, an obstacle or another robot.
    """
    # unicycle, midpoint rule
    turn = w * dt * moving
    half = robot_yaw + 0.5 * turn
    step_len = (v * dt * moving).unsqueeze(-1)
    robot_pos = robot_pos + step_len * torch.stack((half.cos(), half.sin()), -1)
    robot_yaw = torch.remainder(robot_yaw + turn + torch.pi, 2 * torch.pi) - torch.pi
    movers = move_obstacles(movers, fresh_target, robot_pos, robot_active & robot_done, robot_radius, statics, dt, waypoints)
    hit = robot_hits(robot_pos, robot_active, robot_radius, movers, statics)
    return robot_pos, robot_yaw, movers, hit & moving
