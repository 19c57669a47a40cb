"""The mover shield (``robots.mover_shield``): commands that a moving obstacle would run into replaced."""

import math

import pytest
import torch
from conftest import MID, empty_env, place, step

from mrta.envs.physics import MovingDiscs, StaticShapes
from mrta.envs.scenario import ScenarioError, load_scenario
from mrta.envs.shield import candidates, shield

GRID = candidates(0.26, 1.82)


def one_arena(mover_xy, mover_vel):
    """One robot at (1, 2.5) facing +y in an empty 5 m arena with one mover of radius 0.2."""
    movers = MovingDiscs(torch.tensor([[mover_xy]]), torch.tensor([[mover_vel]]), torch.tensor([[0.2]]),
                         torch.tensor([[True]]), torch.zeros(1, 1, 2))
    none = torch.zeros(1, 0)
    statics = StaticShapes(torch.zeros(1, 0, 2), torch.zeros(1, 0, 2), none, none.bool(), torch.zeros(1, 0, 2),
                           none, none.bool(), torch.tensor([5.0]))
    return torch.tensor([[[1.0, 2.5]]]), torch.tensor([[math.pi / 2]]), movers, statics


def run(v, w, mover_xy, mover_vel, acting=True):
    pos, yaw, movers, statics = one_arena(mover_xy, mover_vel)
    return shield(torch.tensor([[v]]), torch.tensor([[w]]), pos, yaw, torch.tensor([[acting]]), 0.2, movers,
                  statics, GRID, horizon=1.0, margin=0.05, dt=0.1)


def test_a_command_that_keeps_clear_of_the_movers_passes_unchanged():
    v, w = run(0.13, 0.4, (3.5, 2.5), (-0.2, 0.0))  # the mover is 2.1 m away: 1 s brings it 0.2 m
    assert (v.item(), w.item()) == (torch.tensor(0.13).item(), torch.tensor(0.4).item())


def test_standing_in_a_movers_path_is_replaced_by_a_way_out():
    v, w = run(0.0, 0.0, (1.55, 2.5), (-0.2, 0.0))  # 0.15 m apart, closing at 0.2 m/s
    assert v.item() != 0.0
    pos, yaw, movers, statics = one_arena((1.55, 2.5), (-0.2, 0.0))
    from mrta.envs.shield import mover_clearance, paths
    own = mover_clearance(paths(pos[0], yaw[0], torch.zeros(1, 1), torch.zeros(1, 1), 10, 0.1), 0.2,
                          MovingDiscs(*(x[0:1] for x in movers)), 0.1)
    chosen = mover_clearance(paths(pos[0], yaw[0], v.view(1, 1), w.view(1, 1), 10, 0.1), 0.2,
                             MovingDiscs(*(x[0:1] for x in movers)), 0.1)
    assert own.item() < 0 < chosen.item()  # standing still it is hit within the horizon; the choice is clear


def test_a_robot_that_is_not_acting_is_left_alone():
    assert run(0.0, 0.0, (1.55, 2.5), (-0.2, 0.0), acting=False) == (torch.tensor([[0.0]]), torch.tensor([[0.0]]))


@pytest.mark.parametrize("backend", ["torch", "pymunk"])
def test_a_standing_robot_steps_out_of_a_movers_way(backend):
    if backend == "pymunk":
        pytest.importorskip("pymunk")
    hits = []
    for horizon in (None, 1.0):
        env = empty_env(robots={"mover_shield": horizon}, sim={"backend": backend})
        place(env, robots=[(1.0, 2.5, math.pi / 2)], goals=[(4.0, 4.5)], moving=(2.5, 2.5, 0.2, -0.2, 0.0))
        hits.append(any(step(env, MID, MID)["agents", "collision"].any() for _ in range(60)))
    assert hits == [True, False]


def test_off_by_default_and_bad_values_are_named():
    assert load_scenario("full").robots.mover_shield is None
    with pytest.raises(ScenarioError, match="robots.mover_shield"):
        load_scenario("full", robots={"mover_shield": 0.0})
    with pytest.raises(ScenarioError, match="robots.mover_shield_margin"):
        load_scenario("full", robots={"mover_shield_margin": -0.1})
