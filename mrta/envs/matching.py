"""The team's matching: a minimum-total-distance assignment of robots to distinct goals, for a
batch of small problems at once: the matching the ``assigned_progress`` reward pays for and the
``goal_assigned`` observation shows. Its objective is the Hungarian baselines' (which solve it arena
by arena with ``scipy.optimize.linear_sum_assignment``, ``mrta.eval.baselines.assign_goals``).
"""

from __future__ import annotations

import itertools
import math

import torch
from torch import Tensor

from mrta.envs.scenario import ScenarioError


def assignment_one_hot(cost: Tensor, robots: Tensor, goals: Tensor) -> Tensor:
    """``[B, R, G]``: 1 at each matched robot's goal of ``assign_goals(cost, robots, goals)``, 0
    elsewhere (all 0 for a robot left without a goal): the ``goal_assigned`` observation."""
    goal, has = assign_goals(cost, robots, goals)
    return torch.nn.functional.one_hot(goal, cost.shape[-1]).to(cost.dtype) * has.unsqueeze(-1)


_PERMUTATIONS: dict[tuple[int, int, torch.device], Tensor] = {}
MAX_PERMUTATIONS = 5040
"""``assign_goals`` enumerates matchings up to this many (7 goals for 7 robots)."""


def assign_goals(cost: Tensor, robots: Tensor, goals: Tensor) -> tuple[Tensor, Tensor]:
    """A minimum-total-cost matching of the ``robots`` (``[B, R]`` mask) to distinct ``goals``
    (``[B, G]`` mask) under ``cost`` (``[B, R, G]``, finite), as many robots matched as there are
    goals to match them to. Returns each robot's goal index ``[B, R]`` and whether it has one.

    Every matching of the slots is scored at once (``G! / (G - R)!`` of them: 24 for four robots
    and four goals), so a batch costs one gather and one ``argmin``; larger slot counts than
    ``MAX_PERMUTATIONS`` matchings are refused. Ties go to the first matching in lexicographic order.
    """
    B, R, G = cost.shape
    transpose = G < R  # match goals to robots instead: fewer matchings
    if transpose:
        cost, robots, goals = cost.transpose(1, 2), goals, robots
        R, G = G, R
    count = math.perm(G, R)
    if count > MAX_PERMUTATIONS:
        raise ScenarioError(f"assign_goals: {R} x {G} slots have {count} matchings (at most {MAX_PERMUTATIONS})")
    key = (R, G, cost.device)
    if key not in _PERMUTATIONS:
        _PERMUTATIONS[key] = torch.tensor(list(itertools.permutations(range(G), R)), device=cost.device).view(-1, R)
    perms = _PERMUTATIONS[key]  # [P, R]: goal of each robot
    # an unavailable goal costs more than any real distance; a robot that needs none costs nothing
    big = cost.abs().amax().clamp_min(1.0) * (R + 1)
    c = torch.where(goals.unsqueeze(1), cost, big) * robots.unsqueeze(-1)
    total = c.gather(2, perms.T.unsqueeze(0).expand(B, -1, -1)).sum(1)  # [B, P]
    best = perms[total.argmin(-1)]  # [B, R]
    matched = robots & goals.gather(1, best)
    if not transpose:
        return best, matched
    # back from goals -> robots to robots -> goals
    robot_goal = torch.zeros(B, G, dtype=torch.long, device=cost.device)
    has = torch.zeros(B, G, dtype=torch.bool, device=cost.device)
    rows = torch.arange(B, device=cost.device).unsqueeze(-1).expand(-1, R)
    robot_goal[rows, best] = torch.arange(R, device=cost.device).expand(B, -1)
    has[rows, best] = matched
    return robot_goal, has
