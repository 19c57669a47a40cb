"""The reward of paper eq. 3-8, composed from named, weighted terms.

Eq. 3 gives event rewards (reaching an unclaimed goal, reaching an occupied one, colliding)
that *replace* the motion reward on the step they happen; otherwise the reward is the weighted
sum of motion terms. A motion term is any function ``term(inputs: RewardInputs, **params) ->
[B, R]`` registered in ``REWARD_TERMS`` (or named ``package.module:function`` in the YAML), so a
new shaping is a function and a YAML line, not a change to the simulator.

Choices where the paper is silent or broken are in ``docs/paper-deviations.md``.
"""

from __future__ import annotations

import importlib
import inspect
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import torch
from torch import Tensor

from mrta.envs.matching import assign_goals
from mrta.envs.scenario import ScenarioError
from mrta.envs.scenario_sections import Reward


@dataclass
class RewardInputs:
    """Everything a motion term may read, computed once per step by the environment."""

    dist: Tensor
    """``[B, R, G]`` robot-to-goal distances now."""
    bearing: Tensor
    """``[B, R, G]`` goal bearings in each robot's frame, in ``[-pi, pi]``."""
    dist0: Tensor
    """``[B, R, G]`` the same distances at the start of the episode."""
    prev_dist: Tensor
    """``[B, R, G]`` the distances one step earlier."""
    target: Tensor
    """``[B, R]`` index of each robot's nearest unclaimed active goal (the paper's "nearest goal")."""
    has_target: Tensor
    """``[B, R]`` whether such a goal exists."""
    lidar_min: Tensor
    """``[B, R]`` the smallest lidar reading of this step."""
    robot_active: Tensor
    """``[B, R]`` robot slots used in this episode."""
    time: Tensor
    """``[B]`` seconds since the episode started."""
    t_max: Tensor
    """``[B]`` the episode's time limit."""
    control_period: float
    """Seconds per step."""
    claimable: Tensor
    """``[B, G]`` active goals nobody holds (after this step's claims)."""
    goal_owner: Tensor
    """``[B, G]`` the robot holding each goal after this step's claims (-1: free)."""
    driving: Tensor
    """``[B, R]`` robots still driving after this step (active, not parked on a goal)."""
    mover_gap: Tensor
    """``[B, R]`` free distance from each robot to the nearest active moving obstacle (surface to
    surface, m; ``inf`` without one). World state the lidar does not give: for rewards only."""

    def at_target(self, x: Tensor) -> Tensor:
        """``x[b, r, target[b, r]]`` for a ``[B, R, G]`` tensor."""
        return x.gather(-1, self.target.unsqueeze(-1)).squeeze(-1)


TermFn = Callable[..., Tensor]
REWARD_TERMS: dict[str, TermFn] = {}


def register_reward_term(name: str) -> Callable[[TermFn], TermFn]:
    """Decorator: make ``fn(inputs, **params) -> [B, R]`` available as ``reward.terms.<name>``."""

    def deco(fn: TermFn) -> TermFn:
        REWARD_TERMS[name] = fn
        return fn

    return deco


@register_reward_term("distance")
def distance_term(x: RewardInputs, *, scale: float = 7.0, base: float = 0.05) -> Tensor:
    """Eq. 4: ``7 * 0.05^(d_t / d_0)`` to the nearest goal; grows from 0.35 at the start to 7 at the goal."""
    ratio = x.at_target(x.dist) / x.at_target(x.dist0).clamp_min(1e-6)
    return torch.where(x.has_target, scale * base**ratio, 0.0)


@register_reward_term("heading")
def heading_term(x: RewardInputs) -> Tensor:
    """Eq. 5 (missing from the paper): ``cos(bearing)`` of the nearest goal, 1 facing it, -1 away."""
    return torch.where(x.has_target, torch.cos(x.at_target(x.bearing)), 0.0)


@register_reward_term("obstacle")
def obstacle_term(x: RewardInputs, *, gain: float = 2.46, offset: float = 0.76, clip_max: float | None = None) -> Tensor:
    """Eq. 6: ``2.46 log10(min lidar) + 0.76``; negative below about 0.49 m. ``clip_max`` caps it."""
    r = gain * torch.log10(x.lidar_min.clamp_min(1e-3)) + offset
    return r if clip_max is None else r.clamp_max(clip_max)


@register_reward_term("others")
def others_term(x: RewardInputs, *, scale: float = 0.5, floor: float = -10.0) -> Tensor:
    """Eq. 7: ``max(0.5 log10(nd_t / nd_0), -10)``, nd = distance of the nearest other robot to
    this robot's nearest goal, now and at the episode start; 0 without other robots."""
    B, R, G = x.dist.shape
    # laid out [b, i, j] (robot i, other robot j), so the search over j runs along the
    # contiguous last dimension
    tgt = x.target.unsqueeze(-1).expand(B, R, R)  # [b, i, j] = target of robot i
    nd = x.dist.transpose(1, 2).gather(1, tgt)  # [b, i, j]: robot j's distance to robot i's target
    nd0 = x.dist0.transpose(1, 2).gather(1, tgt)
    eye = torch.eye(R, dtype=torch.bool, device=x.dist.device)
    valid = x.robot_active.unsqueeze(1) & ~eye  # j is another active robot
    j = torch.where(valid, nd, torch.inf).argmin(-1, keepdim=True)  # nearest other robot to each target
    ratio = nd.gather(2, j).squeeze(2) / nd0.gather(2, j).squeeze(2).clamp_min(1e-6)
    r = (scale * torch.log10(ratio.clamp_min(1e-12))).clamp_min(floor)
    return torch.where(valid.any(2) & x.has_target, r, 0.0)


@register_reward_term("mover_gap")
def mover_gap_term(x: RewardInputs, *, margin: float = 1.0) -> Tensor:
    """Not in the paper: ``-(1 - gap / margin)`` while the free gap to the nearest moving obstacle
    is under ``margin`` m (-1 at contact), 0 beyond. A moving obstacle hits a robot that does not
    get out of its way, and a robot that only drives forward needs about a metre of warning to
    turn away; the lidar term (eq. 6) starts at 0.49 m, for any obstacle."""
    if not margin > 0:
        raise ScenarioError(f"reward.terms.mover_gap.margin must be > 0 (m), got {margin!r}")
    return -(1.0 - x.mover_gap / margin).clamp(0.0, 1.0)


@register_reward_term("time")
def time_term(x: RewardInputs, *, mode: str = "negative") -> Tensor:
    """Eq. 8. ``printed``: ``max(-t/T_max, 0)``, always 0 as printed; ``negative``: ``-t/T_max``."""
    if mode not in ("negative", "printed"):
        raise ScenarioError(f"reward.terms.time.mode must be 'negative' or 'printed', got {mode!r}")
    r = -(x.time / x.t_max).unsqueeze(-1).expand_as(x.robot_active)
    return r.clamp_min(0.0) if mode == "printed" else r


@register_reward_term("progress")
def progress_term(x: RewardInputs, *, scale: float = 10.0) -> Tensor:
    """Not in the paper: potential-based progress ``scale * (d_{t-1} - d_t)`` towards the nearest goal."""
    return torch.where(x.has_target, scale * (x.at_target(x.prev_dist) - x.at_target(x.dist)), 0.0)


@register_reward_term("assigned_progress")
def assigned_progress_term(x: RewardInputs, *, scale: float = 10.0) -> Tensor:
    """Not in the paper: ``progress`` towards the goal the team's best allocation gives each robot
    instead of its nearest goal: the driving robots are matched to the unclaimed goals so that
    their summed straight-line distance one step earlier is smallest (``assign_goals``, re-solved
    every step: the allocation of the Hungarian baselines), and each robot earns ``scale * (d_{t-1}
    - d_t)`` towards its match; 0 for a robot left without a goal."""
    goal, has = assign_goals(x.prev_dist, x.driving, x.claimable)
    gain = x.prev_dist.gather(-1, goal.unsqueeze(-1)) - x.dist.gather(-1, goal.unsqueeze(-1))
    return torch.where(has, scale * gain.squeeze(-1), 0.0)


def matched_claims(x: RewardInputs, acting: Tensor, claimed: Tensor) -> Tensor:
    """``[B, R]``: the ``claimed`` robots whose goal is the one the team's matching gave them at
    the start of the step: ``assign_goals`` over the robots then ``acting``, the goals then free
    and the distances then (``prev_dist``), the same matching as the ``goal_assigned`` they saw."""
    R = claimed.shape[1]
    mine = x.goal_owner.unsqueeze(1) == torch.arange(R, device=claimed.device).view(1, R, 1)  # [B, R, G]
    taken_now = (mine & claimed.unsqueeze(-1)).any(1)  # [B, G]
    goal, has = assign_goals(x.prev_dist, acting, x.claimable | taken_now)
    return claimed & has & mine.gather(-1, goal.unsqueeze(-1)).squeeze(-1)


def _resolve(name: str) -> TermFn:
    if name in REWARD_TERMS:
        return REWARD_TERMS[name]
    if ":" in name:
        module, _, attr = name.partition(":")
        try:
            return getattr(importlib.import_module(module), attr)
        except (ImportError, AttributeError) as e:
            raise ScenarioError(f"reward.terms.{name}: cannot import {name!r} ({e})") from e
    raise ScenarioError(f"reward.terms.{name}: unknown reward term (known: {sorted(REWARD_TERMS)}, or 'module:function')")


EVENT_TERMS = ("goal", "occupied_goal", "collision")


class RewardFunction:
    """Turns step events and ``RewardInputs`` into the per-robot reward and its named parts.

    Weights are per environment (``[B, T]``) so that a curriculum stage can reweight terms
    from each environment's next reset on; the set of terms and their parameters are fixed.
    """

    def __init__(self, cfg: Reward, num_envs: int, device: torch.device) -> None:
        self.names = list(cfg.terms)
        self.fns: list[TermFn] = []
        self.params: list[dict[str, Any]] = []
        for name, raw in cfg.terms.items():
            fn = _resolve(name)
            params = dict(raw)
            if "weight" not in params:
                raise ScenarioError(f"reward.terms.{name}.weight is missing")
            params.pop("weight")
            sig = inspect.signature(fn)
            allowed = [p for p in list(sig.parameters)[1:]]
            for key in params:
                if key not in allowed:
                    raise ScenarioError(f"reward.terms.{name}.{key}: unknown parameter (allowed: weight, {', '.join(allowed)})")
            self.fns.append(fn)
            self.params.append(params)
        self.event = {"goal": cfg.goal, "occupied_goal": cfg.occupied_goal, "collision": cfg.collision}
        self.goal_unmatched = cfg.goal_unmatched
        self.weights = self._weights(cfg).to(device).expand(num_envs, -1).clone()
        self.stage_weights_by_id: dict[int, Tensor] = {0: self.weights[0].clone()}
        """Weights of each stage a reset may draw, by stage id (see ``MultiRobotEnv.set_stage``)."""

    def _weights(self, cfg: Reward) -> Tensor:
        if list(cfg.terms) != self.names:
            raise ScenarioError(f"reward.terms must name the same terms in the same order as the environment's: {self.names}")
        for name, raw in cfg.terms.items():
            w = raw.get("weight")
            if isinstance(w, bool) or not isinstance(w, int | float):
                raise ScenarioError(f"reward.terms.{name}.weight must be a number, got {w!r}")
        return torch.tensor([float(cfg.terms[n]["weight"]) for n in self.names])

    def stage_weights(self, cfg: Reward) -> Tensor:
        """Validated weights of a stage's reward config (only the weights may change)."""
        weights = self._weights(cfg)
        for i, name in enumerate(self.names):
            if {k: v for k, v in cfg.terms[name].items() if k != "weight"} != self.params[i]:
                raise ScenarioError(f"reward.terms.{name}: only the weight may change between stages")
        if ({"goal": cfg.goal, "occupied_goal": cfg.occupied_goal, "collision": cfg.collision} != self.event
                or cfg.goal_unmatched != self.goal_unmatched):
            raise ScenarioError("reward.goal/goal_unmatched/occupied_goal/collision cannot change between stages")
        return weights.to(self.weights.device)

    def set_stages(self, weights: dict[int, Tensor]) -> None:
        """The weights of every stage a reset may draw, by stage id (``stage_weights`` of each)."""
        self.stage_weights_by_id = dict(weights)

    def reset(self, idx: Tensor, stage_id: Tensor) -> None:
        """Weights of the stage each environment in ``idx`` starts (``stage_id``: ``[n]``)."""
        table = self.stage_weights_by_id
        if len(table) == 1:
            self.weights[idx] = next(iter(table.values()))
            return
        for sid, w in table.items():
            self.weights[idx[stage_id == sid]] = w

    def __call__(self, x: RewardInputs, acting: Tensor, collided: Tensor, claimed: Tensor, occupied: Tensor) -> tuple[Tensor, dict[str, Tensor]]:
        """Reward ``[B, R]`` and its parts by name; the parts sum to the reward exactly."""
        ev_collide = acting & collided
        ev_goal = acting & claimed & ~collided
        ev_occ = acting & occupied & ~collided & ~claimed
        moving = acting & ~(ev_collide | ev_goal | ev_occ)
        parts: dict[str, Tensor] = {}
        total = torch.zeros_like(x.dist[..., 0])
        for i, (name, fn) in enumerate(zip(self.names, self.fns, strict=True)):
            value = torch.where(moving, self.weights[:, i : i + 1] * fn(x, **self.params[i]), 0.0)
            parts[name] = value
            total = total + value
        for name, mask in (("goal", ev_goal), ("occupied_goal", ev_occ), ("collision", ev_collide)):
            value = mask.float() * self.event[name]
            parts[name] = value
            total = total + value
        if self.goal_unmatched is not None:  # a claim of a goal the matching gave another robot
            unmatched = ev_goal & ~matched_claims(x, acting, claimed)
            value = unmatched.float() * (self.goal_unmatched - self.event["goal"])
            parts["goal"] = parts["goal"] + value
            total = total + value
        return total, parts
