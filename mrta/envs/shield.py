"""The mover shield: a safety filter between the policy and the robots.

Each step it rolls every acting robot's command forward over a short horizon, holding it
constant, against the moving obstacles extrapolated at their current velocities. A command
whose disc stays ``margin`` clear of every mover over the horizon passes unchanged; otherwise
the robot takes the candidate command (a fixed 5 x 5 grid of forward, stopped and reverse
speeds by left, straight and right turns, the policy's own command first) that keeps the
largest clearance over the same horizon from the movers and from the returns of its own last
scan (held still: static obstacles, walls, other robots).

Its inputs are what a robot has: its pose, its scan, and the moving obstacles' positions and
velocities, which on a robot come from a tracker (the ``observation.movers`` tracks); the
simulator gives it the true ones, or those of a few steps earlier brought forward by their age
(``DelayedMovers`` and ``predicted``: a tracker's latency), or each robot's own tracks from its
scans (``mrta.envs.tracker``, ``robots.mover_shield_tracks: scan``).
"""

from __future__ import annotations

import torch
from torch import Tensor

from mrta.envs.geometry import masked_min
from mrta.envs.physics import MovingDiscs

FAR = 1e6
"""Where a beam without a return is put (m): farther from any path than every return is."""

SEEN_TOLERANCE = 0.05
"""How far (m) outside a mover's disc a return of the scan may lie and still count as one of its
(``seen_by_scan``): a pooled reading's bearing is the mean of its beams'."""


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


def mover_clearance(p: Tensor, radius: float, movers: MovingDiscs, dt: float, known: Tensor | None = None) -> Tensor:
    """``[N, K]`` smallest free distance from discs moving along ``p`` ``[N, K, T, 2]`` (see
    ``paths``) to the ``[N, M]`` movers going straight on at their current velocities; ``known``
    ``[N, K, M]``: the movers each path's robot knows of (default: every active one)."""
    t = torch.arange(1, p.shape[2] + 1, device=p.device, dtype=p.dtype)
    m = movers.pos.unsqueeze(1) + movers.vel.unsqueeze(1) * (dt * t).view(1, -1, 1, 1)  # [N, T, M, 2]
    gap = (p.unsqueeze(-2) - m.unsqueeze(1)).norm(dim=-1) - movers.r[:, None, None, :] - radius  # [N, K, T, M]
    mask = movers.active[:, None, :] if known is None else known
    return masked_min(gap, mask.unsqueeze(-2)).amin(-1)


def scan_returns(pos: Tensor, yaw: Tensor, ranges: Tensor, angles: Tensor, range_max: float) -> tuple[Tensor, Tensor]:
    """The world points ``[..., L, 2]`` of the readings ``ranges`` ``[..., L]`` taken at bearings
    ``angles`` ``[L]`` from heading ``yaw`` ``[...]`` at ``pos`` ``[..., 2]``, and which of them
    are returns ``[..., L]`` (readings of 0 or at ``range_max`` return nothing)."""
    bearing = yaw.unsqueeze(-1) + angles
    points = pos.unsqueeze(-2) + ranges.unsqueeze(-1) * torch.stack((bearing.cos(), bearing.sin()), -1)
    return points, (ranges > 0) & (ranges < range_max - 1e-4)


def seen_by_scan(movers: MovingDiscs, pos: Tensor, yaw: Tensor, ranges: Tensor, angles: Tensor,
                 range_max: float) -> Tensor:
    """``[B, R, M]`` whether a return of robot ``r``'s scan ``ranges`` ``[B, R, L]`` (bearings
    ``angles`` ``[L]`` from its heading ``yaw`` ``[B, R]`` at ``pos`` ``[B, R, 2]``) lies within
    ``SEEN_TOLERANCE`` of active mover ``m``'s disc: the movers a tracker on the robot would
    report from this scan."""
    points, returns = scan_returns(pos, yaw, ranges, angles, range_max)
    gap = (points.unsqueeze(-2) - movers.pos[:, None, None]).norm(dim=-1) - movers.r[:, None, None]  # [B, R, L, M]
    return ((gap <= SEEN_TOLERANCE) & returns.unsqueeze(-1)).any(-2) & movers.active.unsqueeze(1)


def scan_clearance(p: Tensor, pos: Tensor, yaw: Tensor, ranges: Tensor, angles: Tensor, range_max: float,
                   radius: float) -> Tensor:
    """``[N, K]`` smallest free distance from discs moving along ``p`` ``[N, K, T, 2]`` to the
    returns of the robots' scans ``ranges`` ``[N, L]`` (bearings ``angles`` ``[L]`` from the
    heading ``yaw`` ``[N]`` at ``pos`` ``[N, 2]``), held still; readings of 0 or at ``range_max``
    return nothing."""
    N, K, T, _ = p.shape
    points, seen = scan_returns(pos, yaw, ranges, angles, range_max)
    points = torch.where(seen.unsqueeze(-1), points, FAR)  # no return: a point no path comes near
    # Distances computed pair by pair (not through a matrix product): the values of the norm of
    # each difference, without the [N, K * T, L, 2] differences in memory.
    d = torch.cdist(p.reshape(N, K * T, 2), points, compute_mode="donot_use_mm_for_euclid_dist")
    clear = d.amin(-1).view(N, K, T).amin(-1) - radius
    return torch.where(seen.any(-1, keepdim=True), clear, torch.inf)


class DelayedMovers:
    """The moving obstacles as a tracker with a fixed latency reports them to the shield: each
    call stores the current positions and velocities of ``[B, M]`` movers and returns those of
    ``steps`` calls earlier, or of the first call since the arena's last ``reset`` where fewer
    have passed (a new episode has no older tracks), with each arena's age of them in calls."""

    def __init__(self, steps: int, num_envs: int, device: torch.device | str) -> None:
        if steps < 1:
            raise ValueError(f"steps must be >= 1, got {steps}")
        self.steps = steps
        self.age = torch.zeros(num_envs, dtype=torch.long, device=device)
        """Calls since each arena's reset, at most ``steps``."""
        self.head = 0
        self.pos: Tensor | None = None
        """``[steps + 1, B, M, 2]`` the last calls' positions, a ring ending at ``head``."""
        self.vel: Tensor | None = None

    def reset(self, idx: Tensor) -> None:
        """Arenas ``idx`` begin a new episode: their next call returns its own movers."""
        self.age[idx] = 0

    def __call__(self, movers: MovingDiscs) -> tuple[MovingDiscs, Tensor]:
        if self.pos is None:
            self.pos = movers.pos.new_zeros((self.steps + 1, *movers.pos.shape))
            self.vel = torch.zeros_like(self.pos)
        self.head = (self.head + 1) % (self.steps + 1)
        self.pos[self.head] = movers.pos
        self.vel[self.head] = movers.vel
        age = self.age
        slot = (self.head - age) % (self.steps + 1)
        arena = torch.arange(slot.shape[0], device=slot.device)
        self.age = (age + 1).clamp(max=self.steps)
        return movers._replace(pos=self.pos[slot, arena], vel=self.vel[slot, arena]), age


def tracked(movers: MovingDiscs, position_std: float, velocity_std: float, generator: torch.Generator) -> MovingDiscs:
    """``movers`` with a fresh zero-mean Gaussian error of ``position_std`` (m) on each position
    coordinate and ``velocity_std`` (m/s) on each velocity component: a tracker's report."""
    def noisy(x: Tensor, std: float) -> Tensor:
        return x + std * torch.randn(x.shape, generator=generator, device=x.device, dtype=x.dtype) if std else x
    return movers._replace(pos=noisy(movers.pos, position_std), vel=noisy(movers.vel, velocity_std))


def predicted(movers: MovingDiscs, age: Tensor) -> MovingDiscs:
    """``movers`` reported ``age`` ``[B]`` seconds ago brought forward to now at their velocities
    then: what a shield does with stamped tracks."""
    return movers._replace(pos=movers.pos + movers.vel * age.to(movers.pos.dtype).view(-1, 1, 1))


def shield(v: Tensor, w: Tensor, pos: Tensor, yaw: Tensor, acting: Tensor, radius: float,
           movers: MovingDiscs, ranges: Tensor, angles: Tensor, range_max: float, grid: Tensor, *,
           horizon: float, margin: float, dt: float, known: Tensor | None = None) -> tuple[Tensor, Tensor]:
    """The commands ``v``, ``w`` ``[B, R]`` of the ``acting`` robots after the shield (see the
    module) against the arena's ``movers`` ``[B, M]`` or each robot's own tracks ``[B, R, M]``
    (``mrta.envs.tracker``), with their scans ``ranges`` ``[B, R, L]`` at ``angles`` ``[L]``: unchanged where
    the robot's own command keeps ``margin`` from every mover it knows of (``known`` ``[B, R, M]``,
    e.g. ``seen_by_scan``; default: every active one) for ``horizon`` seconds, else the clearest
    of the policy's command and ``grid`` ``[K, 2]``. The candidates are only rolled out for the
    robots that need them."""
    steps = max(1, round(horizon / dt))
    B, R = v.shape
    own = paths(pos.reshape(-1, 2), yaw.reshape(-1), v.reshape(-1, 1), w.reshape(-1, 1), steps, dt)
    per_robot = movers.pos.dim() == 4
    if per_robot:  # each robot's own tracks: one row per robot
        if known is not None:
            raise ValueError("known applies to the arena's movers [B, M], not to each robot's own tracks [B, R, M]")
        movers = MovingDiscs(*(x.flatten(0, 1) for x in movers))
        unsafe = acting & (mover_clearance(own, radius, movers, dt).view(B, R) < margin)
    else:  # each arena's robots as the candidates of one row: no copy of the movers
        unsafe = acting & (mover_clearance(own.view(B, R, steps, 2), radius, movers, dt, known) < margin)
    idx = unsafe.view(-1).nonzero().squeeze(-1)  # robots, flat over [B * R]
    if idx.numel() == 0:
        return v, w
    n, K = idx.numel(), grid.shape[0]
    cand_v = torch.cat((v.reshape(-1)[idx, None], grid[:, 0].expand(n, K)), -1)  # [n, 1 + K]
    cand_w = torch.cat((w.reshape(-1)[idx, None], grid[:, 1].expand(n, K)), -1)
    pos_n, yaw_n = pos.reshape(-1, 2)[idx], yaw.reshape(-1)[idx]
    p = paths(pos_n, yaw_n, cand_v, cand_w, steps, dt)  # [n, 1 + K, T, 2]
    known_n = None if known is None else known.reshape(B * R, 1, -1)[idx].expand(-1, p.shape[1], -1)
    rows = idx if per_robot else idx // R
    to_movers = mover_clearance(p, radius, MovingDiscs(*(x[rows] for x in movers)), dt, known_n)
    to_scan = scan_clearance(p, pos_n, yaw_n, ranges.reshape(B * R, -1)[idx], angles, range_max, radius)
    best = torch.minimum(to_movers, to_scan).argmax(-1, keepdim=True)  # ties: the policy's own first
    v = v.reshape(-1).index_put((idx,), cand_v.gather(-1, best).squeeze(-1)).view(B, R)
    w = w.reshape(-1).index_put((idx,), cand_w.gather(-1, best).squeeze(-1)).view(B, R)
    return v, w
