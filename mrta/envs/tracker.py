"""A moving-obstacle tracker that reads only what a robot has: its own lidar scans, its pose
(odometry or localisation) and its teammates' positions (the team shares them).

Each control period, for every robot:

1. **Free space.** A return lies in former free space when the scan of ``window`` periods
   earlier, at the two bearings either side of it (seen from where the robot was then),
   reached more than ``FREE`` beyond it. Static things never do; the leading surface of a
   moving obstacle does.
2. **Candidates.** The scan's returns are cut into segments of adjacent readings less than
   ``JOIN`` apart, and so are its returns in former free space alone (a mover touching a wall
   or an obstacle joins that one's segment; its leading returns stand apart). A segment small
   enough to be a moving cylinder of radius ``radius``, with two returns or more and not at a
   teammate, is a candidate; its centre is put ``PUSH`` radii behind the mean of its returns,
   seen from the robot. The ``NEAREST`` candidates go on.
3. **Tracks.** Each live track takes the nearest unused candidate within ``TRACK_GATE`` of its
   prediction and updates its centre and velocity with an alpha-beta filter; a track without
   one lives on its prediction for ``COAST`` periods. A candidate with a return in former free
   space that no track took starts a track in a free slot (nearest first), its velocity the
   displacement from the nearest candidate of ``window`` periods earlier (within what
   ``max_speed`` covers plus ``GATE``).

The tracks reported are those updated ``CONFIRM`` times or more, moving at ``min_speed`` or
faster. A mover may hold two tracks (its segment and its leading returns), the second a
little ahead of it. Everything is batched over ``[B, R]`` robots with fixed sizes, so a step
costs the same whatever the scene holds.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor

from mrta.envs.physics import MovingDiscs
from mrta.envs.shield import scan_returns

JOIN = 0.1
"""Largest gap (m) between the returns of adjacent readings of one segment."""

PUSH = 0.9
"""A cylinder's centre lies this many radii behind the mean of the returns on its visible arc
(the mean of a half circle's points lies 0.64 radii in front of its centre, of a narrower arc
closer to 1; 0.9 gave the smallest error on validation episodes)."""

SPREAD = 0.05
"""Slack (m) on top of ``1.2 * radius`` for the farthest return of a candidate from its mean (a
half circle's ends lie 1.19 radii from the mean of its points)."""

FREE = 0.05
"""How far (m) beyond a return the earlier scan must have reached for it to lie in former free space."""

GATE = 0.05
"""Slack (m) on top of ``max_speed * window * dt`` within which a new track's centre finds its
predecessor (its first velocity)."""

TRACK_GATE = 0.15
"""Largest distance (m) from a track's predicted centre to the candidate that updates it."""

ALPHA, BETA = 0.5, 0.2
"""Gains of the alpha-beta filter on each track's centre and velocity."""

COAST = 3
"""Periods a track lives on its prediction without an update."""

CONFIRM = 2
"""Updates a track needs, its birth included, before it is reported."""

NEAREST = 16
"""Candidates kept per robot and period, the nearest: the tracks and their births draw from these."""


def segments(points: Tensor, returns: Tensor) -> tuple[Tensor, Tensor]:
    """Each reading's segment ``[..., L]`` (the index of the segment's last reading, round the
    circular scan) and which readings end one, from the world points ``[..., L, 2]`` of a scan
    and which of them are ``returns``."""
    L = points.shape[-2]
    joined = returns & returns.roll(1, -1) & ((points - points.roll(1, -2)).norm(dim=-1) < JOIN)  # l joins l-1
    ends = ~joined.roll(-1, -1)
    idx = torch.arange(L, device=points.device).expand_as(ends)
    end_idx = torch.where(ends, idx, 3 * L)
    after = torch.cat((end_idx, end_idx + L), -1).flip(-1).cummin(-1).values.flip(-1)[..., :L]  # next end, wrapping
    return torch.where(ends.any(-1, keepdim=True), torch.remainder(after, L), L - 1), ends  # no end: one ring


def in_free_space(points: Tensor, returns: Tensor, pos: Tensor, yaw: Tensor, ranges: Tensor, angle0: float,
                  range_max: float) -> Tensor:
    """``[..., L]`` which returns (world points ``[..., L, 2]``) lie more than ``FREE`` short of
    both readings that bracket their bearing in the scan ``ranges`` ``[..., L]`` taken at ``pos``
    heading ``yaw`` (evenly spaced bearings from ``angle0``); a reading without a return reaches
    ``range_max``."""
    L = ranges.shape[-1]
    rel = points - pos.unsqueeze(-2)
    rho = rel.norm(dim=-1)
    bearing = torch.atan2(rel[..., 1], rel[..., 0]) - yaw.unsqueeze(-1) - angle0
    f = torch.remainder(bearing, 2 * math.pi) * (L / (2 * math.pi))
    lo = f.floor().long().remainder(L)
    hi = (lo + 1).remainder(L)
    reach = torch.where((ranges > 0) & (ranges < range_max - 1e-4), ranges, range_max)
    old = torch.minimum(reach.gather(-1, lo), reach.gather(-1, hi))
    return returns & (old > rho + FREE)


class ScanTracker:
    """Moving obstacles tracked by each of ``[B, R]`` robots from its own scans (see the module)."""

    def __init__(self, num_envs: int, robots: int, *, radius: float, angles: Tensor, range_max: float, dt: float,
                 slots: int = 4, window: int = 4, max_speed: float = 0.5, min_speed: float = 0.08) -> None:
        if window < 1:
            raise ValueError(f"window must be >= 1 control period, got {window}")
        L = angles.shape[0]
        step = torch.diff(angles)
        if not torch.allclose(step, torch.full_like(step, 2 * math.pi / L), atol=1e-5):
            raise ValueError("the scan's bearings must be evenly spaced round the circle")
        self.radius, self.angles, self.angle0 = radius, angles, float(angles[0])
        self.range_max, self.dt, self.window, self.min_speed = range_max, dt, window, min_speed
        self.gate = max_speed * window * dt + GATE
        """How far (m) a centre may be from its predecessor ``window`` periods earlier."""
        device = angles.device
        z = lambda *s, **k: torch.zeros(window, num_envs, robots, *s, device=device, **k)  # noqa: E731
        # the last `window` periods, a ring whose oldest entry is at `head`
        self.pos, self.yaw, self.ranges = z(2), z(), z(L)
        self.centres, self.candidate = z(NEAREST, 2), z(NEAREST, dtype=torch.bool)
        self.seen = z(dtype=torch.bool)
        """Whether each ring entry holds a scan of the current episode."""
        self.head = 0
        t = lambda *s, **k: torch.zeros(num_envs, robots, slots, *s, device=device, **k)  # noqa: E731
        self.track_pos, self.track_vel = t(2), t(2)
        """The tracks ``[B, R, slots, 2]``: filtered centre and velocity."""
        self.hits, self.missed = t(dtype=torch.long), t(dtype=torch.long)
        """Periods each track was updated in, and has gone without an update since the last."""
        self.alive = t(dtype=torch.bool)

    def reset(self, idx: Tensor) -> None:
        """Arenas ``idx`` begin a new episode: nothing is known of their movers."""
        self.seen[:, idx] = False
        self.alive[idx] = False

    def candidates(self, pos: Tensor, yaw: Tensor, ranges: Tensor, team_pos: Tensor,
                   team_active: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """Steps 1 and 2 of the module for the ``NEAREST`` candidates of each robot: centres
        ``[B, R, NEAREST, 2]``, which slots hold one, which have a return in former free space,
        and their distances to the robot."""
        h = self.head
        points, returns = scan_returns(pos, yaw, ranges, self.angles, self.range_max)
        free = in_free_space(points, returns, self.pos[h], self.yaw[h], self.ranges[h], self.angle0, self.range_max)
        free = free & self.seen[h].unsqueeze(-1)
        centre, candidate, n_free, dist = self.discs(points, returns, free, pos)
        # a mover touching a wall or an obstacle joins its segment: its returns in former free space alone
        centre2, candidate2, _, dist2 = self.discs(points, free, free, pos)
        candidate, centre = torch.cat((candidate, candidate2), -1), torch.cat((centre, centre2), -2)
        fresh = torch.cat((candidate[..., : points.shape[-2]] & (n_free > 0), candidate2), -1)
        dist = torch.where(candidate, torch.cat((dist, dist2), -1), torch.inf)
        k = min(NEAREST, dist.shape[-1])
        dist, near = dist.topk(k, dim=-1, largest=False)  # [B, R, k]
        centre = centre.gather(-2, near.unsqueeze(-1).expand(*near.shape, 2))
        mate = ((centre.unsqueeze(-2) - team_pos[:, None, None]).norm(dim=-1) < self.radius) & team_active[:, None, None]
        candidate = dist.isfinite() & ~mate.any(-1)
        fresh = fresh.gather(-1, near) & candidate
        if k < NEAREST:
            pad = NEAREST - k
            centre = torch.cat((centre, centre.new_zeros(*centre.shape[:-2], pad, 2)), -2)
            candidate, fresh = (torch.cat((x, x.new_zeros(*x.shape[:-1], pad)), -1) for x in (candidate, fresh))
            dist = torch.cat((dist, dist.new_full((*dist.shape[:-1], pad), torch.inf)), -1)
        return centre, candidate, fresh, dist

    def discs(self, points: Tensor, returns: Tensor, free: Tensor, pos: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """The segments of ``returns``: centres, which are candidate-sized, their returns in ``free``, distances."""
        seg, ends = segments(points, returns)
        w = returns.to(points.dtype)
        count = torch.zeros_like(w).scatter_add_(-1, seg, w)
        mean = torch.zeros_like(points).scatter_add_(-2, seg.unsqueeze(-1).expand_as(points), points * w.unsqueeze(-1))
        mean = mean / count.clamp_min(1).unsqueeze(-1)
        spread = (points - mean.gather(-2, seg.unsqueeze(-1).expand_as(points))).norm(dim=-1) * w
        spread = torch.zeros_like(w).scatter_reduce_(-1, seg, spread, "amax")
        away = mean - pos.unsqueeze(-2)
        dist = away.norm(dim=-1)
        centre = mean + PUSH * self.radius * away / dist.clamp_min(1e-6).unsqueeze(-1)
        candidate = ends & (count >= 2) & (spread <= 1.2 * self.radius + SPREAD)
        n_free = torch.zeros_like(w).scatter_add_(-1, seg, (free & returns).to(w.dtype))
        return centre, candidate, n_free, dist

    def __call__(self, pos: Tensor, yaw: Tensor, ranges: Tensor, team_pos: Tensor, team_active: Tensor) -> MovingDiscs:
        """The tracks ``[B, R, slots]`` of robots at ``pos`` ``[B, R, 2]`` heading ``yaw``
        ``[B, R]`` from their scans ``ranges`` ``[B, R, L]`` (bearings ``angles``), leaving out
        what lies at a teammate (``team_pos`` ``[B, R, 2]`` where ``team_active``)."""
        h = self.head
        centre, candidate, fresh, dist = self.candidates(pos, yaw, ranges, team_pos, team_active)

        # step 3: each live track takes the nearest unused candidate within TRACK_GATE of its prediction
        pred = self.track_pos + self.track_vel * self.dt
        gap = (pred.unsqueeze(-2) - centre.unsqueeze(-3)).norm(dim=-1)  # [B, R, slots, NEAREST]
        gap = torch.where(candidate.unsqueeze(-2) & self.alive.unsqueeze(-1), gap, torch.inf)
        used = torch.zeros_like(candidate)
        match = torch.zeros_like(self.missed)
        got = torch.zeros_like(self.alive)
        for k in range(gap.shape[-2]):  # in slot order where two tracks want one centre
            g, j = torch.where(used, torch.inf, gap[..., k, :]).min(-1)
            ok = g <= TRACK_GATE
            match[..., k], got[..., k] = j, ok
            used = used | (F.one_hot(j, used.shape[-1]).bool() & ok.unsqueeze(-1))
        seen_c = centre.gather(-2, match.unsqueeze(-1).expand(*match.shape, 2))
        residual = torch.where(got.unsqueeze(-1), seen_c - pred, 0.0)
        self.track_pos = pred + ALPHA * residual
        self.track_vel = self.track_vel + (BETA / self.dt) * residual
        self.hits = self.hits + got.long()
        self.missed = torch.where(got, 0, self.missed + 1)
        self.alive = self.alive & (self.missed <= COAST)

        # births: the nearest unmatched candidates with a return in former free space take the free slots,
        # their velocity the displacement from the nearest centre of `window` periods earlier
        S = self.alive.shape[-1]
        order = torch.where(fresh & ~used, dist, torch.inf).topk(S, dim=-1, largest=False)
        free = ~self.alive
        rank = (free.cumsum(-1) - 1).clamp_min(0)
        src = order.indices.gather(-1, rank)
        born = free & order.values.gather(-1, rank).isfinite()
        new = centre.gather(-2, src.unsqueeze(-1).expand(*src.shape, 2))  # [B, R, slots, 2]
        old = self.centres[h]
        back = (new.unsqueeze(-2) - old.unsqueeze(-3)).norm(dim=-1)  # [B, R, slots, NEAREST]
        back = torch.where((self.candidate[h] & self.seen[h].unsqueeze(-1)).unsqueeze(-2), back, torch.inf)
        g, j = back.min(-1)
        vel0 = (new - old.gather(-2, j.unsqueeze(-1).expand_as(new))) / (self.window * self.dt)
        vel0 = torch.where((g <= self.gate).unsqueeze(-1), vel0, 0.0)
        self.track_pos = torch.where(born.unsqueeze(-1), new, self.track_pos)
        self.track_vel = torch.where(born.unsqueeze(-1), vel0, self.track_vel)
        self.hits = torch.where(born, 1, self.hits)
        self.missed = torch.where(born, 0, self.missed)
        self.alive = self.alive | born

        self.pos[h], self.yaw[h], self.ranges[h] = pos, yaw, ranges
        self.centres[h], self.candidate[h], self.seen[h] = centre, candidate, True
        self.head = (h + 1) % self.window

        active = self.alive & (self.hits >= CONFIRM) & (self.track_vel.norm(dim=-1) >= self.min_speed)
        vel = torch.where(active.unsqueeze(-1), self.track_vel, 0.0)
        return MovingDiscs(self.track_pos, vel, torch.full_like(self.track_pos[..., 0], self.radius), active,
                           self.track_pos)
