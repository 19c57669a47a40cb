"""Classical baselines run through the same environment and harness as the learned policy.

* ``hungarian``: the decoupled approach the paper argues against, made strong: optimal
  assignment of the free goals to the driving robots (``scipy.optimize.linear_sum_assignment``
  on distances, re-solved every step so a goal taken by someone else is re-assigned), then for
  each robot a dynamic-window controller (Fox et al., 1997) that uses only that robot's own
  lidar and goal: every one of the discretised (linear, angular) actions is rolled out for a
  short horizon against the lidar points, unsafe ones are discarded and the one that ends
  closest to the goal (with a bonus for clearance) is taken.
* ``greedy``: each robot drives to its nearest free goal with the same controller; no assignment.
* ``random``: uniform random bins.

Each is a callable ``td -> td`` writing ``("agents", "action", "linear"/"angular")`` bins from
the observation (and, for the assignment, every robot's distances), like the policy module.
"""

from __future__ import annotations

import math
from typing import Literal

import torch
from scipy.optimize import linear_sum_assignment
from tensordict import TensorDictBase

from mrta.envs.actions import ACTION_BINS, bin_speeds
from mrta.envs.scenario import ScenarioSpec

BaselineName = Literal["hungarian", "greedy", "random"]


class DynamicWindowController:
    """Discrete dynamic-window obstacle avoidance on one robot's lidar, batched over robots."""

    def __init__(self, spec: ScenarioSpec, *, horizon: float = 1.5, samples: int = 5, margin: float = 0.06,
                 clearance_weight: float = 0.3, nearest: int = 16) -> None:
        bins = torch.arange(ACTION_BINS)
        v, w = bin_speeds(spec, bins, bins)
        lin_bins = bins[v >= 0]  # forward speeds only (0 .. max)
        v = v[lin_bins]
        vv, ww = torch.meshgrid(v, w, indexing="ij")
        self.lin_index = lin_bins.view(-1, 1).expand_as(vv).reshape(-1)
        self.ang_index = torch.arange(ACTION_BINS).view(1, -1).expand_as(vv).reshape(-1)
        t = torch.linspace(horizon / samples, horizon, samples)  # [K]
        vv, ww = vv.reshape(-1, 1), ww.reshape(-1, 1)  # [C, 1]
        small = ww.abs() < 1e-6
        safe_w = torch.where(small, torch.ones_like(ww), ww)
        x = torch.where(small, vv * t, vv / safe_w * torch.sin(ww * t))
        y = torch.where(small, torch.zeros_like(x), vv / safe_w * (1 - torch.cos(ww * t)))
        self.traj = torch.stack((x, y), -1)  # [C, K, 2] robot-frame poses along each rollout
        self.radius, self.margin, self.k_clear, self.nearest = spec.robots.radius, margin, clearance_weight, nearest
        self.range_max = spec.lidar.range_max
        self.pool = max(1, spec.lidar_bins // 90) if spec.lidar_bins % 90 == 0 else 1  # 4-degree sectors are enough
        bins = spec.lidar_bins // self.pool
        per_bin = spec.lidar.beams // bins
        step = 2 * math.pi / spec.lidar.beams
        self.angles = torch.arange(bins) * per_bin * step + (per_bin - 1) * step / 2  # bin centres
        q = self.traj.reshape(-1, 2)  # [C*K, 2]
        self.qq = (q * q).sum(-1)
        self.qu = q @ torch.stack((torch.cos(self.angles), torch.sin(self.angles)), -1).T  # [C*K, L]

    @staticmethod
    def clearance(lidar: torch.Tensor, qq: torch.Tensor, qu: torch.Tensor, range_max: float, nearest: int,
                  samples: int) -> torch.Tensor:
        """``[N, C]`` smallest distance from each rollout (``samples`` points each) to the lidar points."""
        far = torch.where(lidar < range_max - 1e-3, lidar, 1e3)  # max-range beams hit nothing
        # only the nearest sectors can matter within the horizon (rollouts reach about 0.4 m)
        far, sector = far.topk(min(nearest, far.shape[-1]), dim=-1, largest=False)  # [N, k]
        qu = qu.T[sector].transpose(1, 2)  # [N, C*K, k]
        # |q - l u|^2 = |q|^2 - 2 l (q . u) + l^2 for every rollout point q and lidar point l u
        gap2 = torch.addcmul(qq.view(1, -1, 1) + (far * far).unsqueeze(1), far.unsqueeze(1), qu, value=-2.0)
        return gap2.amin(-1).view(far.shape[0], -1, samples).amin(-1).clamp_min(0).sqrt()

    def __call__(self, dist: torch.Tensor, bearing: torch.Tensor, lidar: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Bins ``[N]`` for robots with a goal at ``dist``, ``bearing`` and lidar ranges ``[N, L]``."""
        goal = torch.stack((dist * torch.cos(bearing), dist * torch.sin(bearing)), -1)  # [N, 2]
        if self.pool > 1:  # min-pool: a sector is as close as its nearest beam
            lidar = lidar.view(lidar.shape[0], -1, self.pool).amin(-1)
        clearance = self.clearance(lidar, self.qq, self.qu, self.range_max, self.nearest, self.traj.shape[1])
        clearance = clearance - self.radius  # [N, C]
        # stop checking a rollout once it has passed the goal: the robot claims it on the way
        end = self.traj[:, -1]  # [C, 2]
        to_goal = (end.unsqueeze(0) - goal.unsqueeze(1)).norm(dim=-1)  # [N, C]
        along = (self.traj.unsqueeze(0) - goal.view(-1, 1, 1, 2)).norm(dim=-1).amin(-1)  # closest approach [N, C]
        cost = torch.minimum(to_goal, along) - self.k_clear * clearance.clamp(max=0.5)
        # safe: keeps the margin, or (already closer than that) at least does not get closer; turning
        # in place never changes the footprint, so a robot pressed against something can still turn
        now = torch.where(lidar < self.range_max - 1e-3, lidar, 1e3).amin(-1, keepdim=True) - self.radius
        ok = (clearance > self.margin) | ((clearance >= now - 1e-3) & (clearance > 0.01))
        cost = torch.where(ok, cost, torch.inf)
        # Ties go to the first action: the turns in place (which all end where they start) to the
        # fastest clockwise one. Turning the same way every time walks a blocked robot around
        # what stands between it and its goal; facing the goal instead leaves it stalled there
        # (docs/results.md, the baselines' notes).
        best = cost.argmin(-1)
        lin, ang = self.lin_index[best], self.ang_index[best]
        # nothing safe: turn in place towards the most open direction
        stuck = ~ok.any(-1)
        if stuck.any():
            open_dir = self.angles[lidar[stuck].argmax(-1)]
            turn = torch.where(torch.remainder(open_dir, 2 * math.pi) < math.pi, ACTION_BINS - 1, 0)
            lin[stuck], ang[stuck] = self.lin_index[0], turn
        return lin, ang


def assign_goals(td: TensorDictBase, rule: Literal["hungarian", "greedy"] = "hungarian") -> torch.Tensor:
    """``[B, R]`` the goal each driving robot heads for (-1: none), from the observation.

    ``hungarian``: the assignment of free (unclaimed) goals to driving robots that minimises the
    summed straight-line distance (``scipy.optimize.linear_sum_assignment``); called every step,
    so a goal claimed by someone else is re-assigned at once. ``greedy``: each robot's nearest
    free goal, shared or not.
    """
    agents = td["agents"]
    obs = agents["observation"]
    dist = obs["goals"][:, :, 0, 0]  # [B, R, G] newest frame, distance channel
    mask = obs["goal_mask"]
    claimed = agents["claimed_goal"].squeeze(-1)  # [B, R]
    B, R, G = dist.shape
    taken = torch.zeros(B, G, dtype=torch.bool)
    rows = claimed >= 0
    taken[rows.nonzero()[:, 0], claimed[rows]] = True
    free = mask & ~taken.unsqueeze(1)
    driving = agents["active"].squeeze(-1)
    cost = torch.where(free, dist, torch.inf)
    if rule == "greedy":
        target = cost.argmin(-1)
        return torch.where(free.any(-1) & driving, target, -1)
    target = torch.full((B, R), -1, dtype=torch.long)
    big = 1e6
    for b in range(B):  # one small assignment per arena (a few robots and goals)
        r_idx = driving[b].nonzero().squeeze(-1)
        g_idx = free[b].any(0).nonzero().squeeze(-1)
        if r_idx.numel() == 0 or g_idx.numel() == 0:
            continue
        c = cost[b][r_idx][:, g_idx].clamp(max=big).numpy()
        rows_, cols = linear_sum_assignment(c)
        target[b, r_idx[rows_]] = g_idx[cols]
    return target


class ScriptedPolicy:
    """Goal choice (by ``rule``) plus the dynamic-window controller, as a ``td -> td`` callable."""

    def __init__(self, spec: ScenarioSpec, rule: BaselineName, *, seed: int = 0) -> None:
        if rule not in ("hungarian", "greedy", "random"):
            raise ValueError(f"unknown baseline {rule!r}: hungarian, greedy or random")
        self.rule = rule
        self.controller = DynamicWindowController(spec)
        self.generator = torch.Generator().manual_seed(seed)

    def targets(self, td: TensorDictBase) -> torch.Tensor:
        """``[B, R]`` the goal each robot drives to (-1: none)."""
        return assign_goals(td, "greedy" if self.rule == "greedy" else "hungarian")

    @torch.no_grad()
    def __call__(self, td: TensorDictBase) -> TensorDictBase:
        agents = td["agents"]
        B, R = agents.batch_size
        if self.rule == "random":
            lin = torch.randint(ACTION_BINS, (B, R), generator=self.generator)
            ang = torch.randint(ACTION_BINS, (B, R), generator=self.generator)
        else:
            obs = agents["observation"]
            target = self.targets(td)
            has = target >= 0
            g = target.clamp_min(0).unsqueeze(-1)
            dist = obs["goals"][:, :, 0, 0].gather(-1, g).squeeze(-1)
            bearing = obs["goals"][:, :, 0, 1].gather(-1, g).squeeze(-1)
            lidar = obs["lidar"][:, :, 0, 0]  # [B, R, L] newest ranges
            lin = torch.full((B, R), int(self.controller.lin_index[0]), dtype=torch.long)  # stand still
            ang = torch.full((B, R), ACTION_BINS // 2, dtype=torch.long)
            if has.any():
                lin[has], ang[has] = self.controller(dist[has], bearing[has], lidar[has])
        td["agents", "action", "linear"] = lin
        td["agents", "action", "angular"] = ang
        return td


def make_baseline(name: str, spec: ScenarioSpec, *, seed: int = 0) -> ScriptedPolicy:
    return ScriptedPolicy(spec, name, seed=seed)  # type: ignore[arg-type]
