"""The collision monitor (``robots.stop_distance``): the linear command capped short of the scan."""

import math

import numpy as np
import pytest
import torch
from conftest import MAX, MID, empty_env, place, step

from mrta.deploy.runner import monitor_speed as monitor_one
from mrta.envs.actions import monitor_speed
from mrta.envs.lidar import beam_angles
from mrta.envs.scenario import ScenarioError, load_scenario

ANGLES = beam_angles(360).view(90, -1).mean(-1)


def wall_ahead(distance: float) -> torch.Tensor:
    """``[1, 1, 90]`` readings of a flat wall ``distance`` ahead (3.5 m elsewhere)."""
    c = ANGLES.cos()
    return torch.where(c > 0, (distance / c).clamp(max=3.5), torch.tensor(3.5)).view(1, 1, 90)


@pytest.mark.parametrize(("distance", "v", "expected"), [
    (1.0, 0.26, 0.26),    # far: the command passes
    (0.26, 0.26, 0.10),   # 0.26 - (0.2 + 0.05) = 1 cm of travel left in 0.1 s
    (0.24, 0.26, 0.0),    # already inside the margin: stop
    (0.24, -0.26, -0.26),  # the wall is ahead, reversing away from it is free
])
def test_speed_is_capped_by_the_free_travel_ahead(distance, v, expected):
    out = monitor_speed(torch.tensor([[v]]), torch.zeros(1, 1), wall_ahead(distance), ANGLES, 0.2, 0.05, 0.1)
    assert out.item() == pytest.approx(expected, abs=2e-3)


def test_numpy_runner_matches_the_simulator():
    g = torch.Generator().manual_seed(0)
    ranges = 0.2 + 3.3 * torch.rand(64, 1, 90, generator=g)
    v = (torch.rand(64, 1, generator=g) - 0.3) * 0.52
    w = (torch.rand(64, 1, generator=g) - 0.5) * 3.64
    ours = monitor_speed(v, w, ranges, ANGLES, 0.2, 0.05, 0.1)
    theirs = [monitor_one(float(v[i, 0]), float(w[i, 0]), ranges[i, 0].double().numpy(), ANGLES.double().numpy(),
                          0.2, 0.05, 0.1) for i in range(64)]
    assert np.allclose(ours[:, 0].numpy(), theirs, atol=1e-5)
    assert (ours[:, 0] != v[:, 0]).any()  # some commands were capped


@pytest.mark.parametrize("backend", ["torch", "pymunk"])
@pytest.mark.parametrize("obstacle", [{"circle": (1.9, 2.5, 0.3)}, {"box": (1.9, 2.5, 0.2, 0.4, 0.3)},
                                      {"robots_ahead": True}])  # head-on: both stop
def test_driving_straight_at_an_obstacle_stops_short_of_it(obstacle, backend):
    if backend == "pymunk":
        pytest.importorskip("pymunk")
    env = empty_env(robots={"stop_distance": 0.02}, observation={"lidar_bins": 90}, sim={"backend": backend})
    shapes = {k: v for k, v in obstacle.items() if k != "robots_ahead"}  # the parameter dict is shared: no pop
    robots = [(1.0, 2.5, 0.0)] + ([(1.9, 2.5, math.pi)] if obstacle.get("robots_ahead") else [])
    place(env, robots=robots, goals=[(4.0, 4.5)], **shapes)
    for _ in range(60):
        nxt = step(env, MAX, MID)
        assert not nxt["agents", "collision"].any()
    assert env.world.robot_pos[0, 0, 0].item() > 1.2  # it drove, then stopped


def test_off_by_default_and_bad_values_are_named():
    env = empty_env()
    place(env, robots=[(1.0, 2.5, 0.0)], goals=[(4.0, 4.5)], circle=(1.9, 2.5, 0.3))
    hit = any(step(env, MAX, MID)["agents", "collision"].any() for _ in range(40))
    assert hit
    with pytest.raises(ScenarioError, match="robots.stop_distance"):
        load_scenario("full", robots={"stop_distance": 0.0})
