"""The held-goal keep-out (``robots.held_goal_margin``): no driving robot enters the tolerance
of a goal another robot holds."""

import math

import numpy as np
import pytest
import torch
from conftest import MAX, MID, empty_env, place, policy_alone, step

from mrta.deploy import LaserScan, PolicyRunner
from mrta.deploy.runner import monitor_speed as monitor_one
from mrta.deploy.runner import open_actor, read_scenario
from mrta.envs.actions import held_goal_speed
from mrta.envs.scenario import ScenarioError, load_scenario

GOAL = (2.5, 2.5)


def pass_by(margin: float | None, backend: str = "torch") -> tuple[bool, float]:
    """Robot 0 parks on the edge of ``GOAL``; robot 1 drives straight along ``y = 2.7``, whose
    line comes 0.2 m from the goal (inside its 0.25 m tolerance) and 0.44 m from robot 0 (clear
    of its disc). Whether robot 1 was ever at the held goal, and its smallest distance to it."""
    env = empty_env(robots={"count": 2, "held_goal_margin": margin}, goals={"count": 2}, sim={"backend": backend})
    place(env, robots=[(2.5, 2.26, math.pi / 2), (1.0, 2.7, 0.0)], goals=[GOAL, (4.6, 4.6)])
    at_held, closest = False, math.inf
    for _ in range(80):
        nxt = step(env, MAX, MID)
        assert not nxt["agents", "collision"].any()
        assert env.world.goal_owner[0, 0].item() == 0  # robot 0 holds the goal from the first step
        at_held |= bool(nxt["agents", "at_claimed_goal"][0, 1])
        closest = min(closest, float((env.world.robot_pos[0, 1] - torch.tensor(GOAL)).norm()))
    return at_held, closest


@pytest.mark.parametrize("backend", ["torch", "pymunk"])
def test_a_robot_passing_a_held_goal_stops_at_its_edge(backend):
    if backend == "pymunk":
        pytest.importorskip("pymunk")
    assert pass_by(None, backend)[0]  # off: it drives through the held goal
    at_held, closest = pass_by(0.01, backend)
    assert not at_held
    assert 0.25 < closest < 0.27  # it drove up to the tolerance plus the margin, then stopped


def test_the_owner_and_a_robot_already_inside_are_not_held_back():
    v, w = torch.full((1, 3), 0.26), torch.zeros(1, 3)
    dist = torch.tensor([[[0.1, 3.0]], [[0.1, 3.0]], [[0.28, 3.0]]]).view(1, 3, 2)
    bearing = torch.zeros(1, 3, 2)  # goal 0 straight ahead of every robot
    owner = torch.tensor([[0, -1]])
    out = held_goal_speed(v, w, dist, bearing, owner, 0.25, 0.01, 0.1)
    # robot 0 owns it, robot 1 is inside its tolerance already, robot 2 has 2 cm to the keep-out's edge
    assert out[0, :2].equal(v[0, :2])
    assert out[0, 2].item() == pytest.approx(0.02 / 0.1)  # 0.28 - 0.26 m in one 0.1 s period
    assert held_goal_speed(v, w, dist, bearing, torch.tensor([[-1, -1]]), 0.25, 0.01, 0.1).equal(v)


def test_runner_applies_the_keep_out_as_the_simulator():
    pytest.importorskip("onnx")
    ACTOR = policy_alone()  # the shipped actor with its default layers off: the keep-out alone
    spec = read_scenario(open_actor(ACTOR))
    empty = LaserScan(np.zeros(360), angle_min=0.0, angle_increment=2 * math.pi / 360, range_min=0.12, range_max=3.5)
    # robot 1 parks on goal 0 at once; robot 0 has goal 0 straight ahead, 5 mm short of the keep-out
    poses = np.array([[1.0, 1.0, 0.0], [1.505, 1.0, math.pi]])
    goals = np.array([[1.265, 1.0], [3.0, 1.5]])
    plain, kept = PolicyRunner(ACTOR, scenario=spec), PolicyRunner(ACTOR, held_goal_margin=0.01)
    plain.reset(empty, poses, goals)
    kept.reset(empty, poses, goals)
    v, w = plain.act(empty, poses, goals)
    assert plain.owner[0] == 1 and v > 0.05  # the policy drives on towards the held goal
    capped = monitor_one(v, w, np.where(plain.owner == 1, plain.dist[0], 0.0), plain.bearing[0], 0.25, 0.01, 0.1)
    assert capped < v
    assert kept.act(empty, poses, goals) == (capped, w)
    with pytest.raises(ValueError, match="held_goal_margin must be a margin > 0"):
        PolicyRunner(ACTOR, held_goal_margin=0.0)


def test_bad_margin_is_refused():
    with pytest.raises(ScenarioError, match="robots.held_goal_margin must be null or a margin > 0"):
        load_scenario("full", robots={"held_goal_margin": 0.0})
    with pytest.raises(ScenarioError, match="robots.held_goal_margin"):
        load_scenario("full", robots={"held_goal_margin": math.nan})


def test_numpy_keep_out_matches_the_simulator():
    from mrta.deploy.runner import held_goal_speed as held_one

    g = torch.Generator().manual_seed(0)
    B, R, G = 64, 4, 4
    v = torch.rand(B, R, generator=g) * 0.26
    w = (torch.rand(B, R, generator=g) - 0.5) * 3.64
    dist = 0.2 + 0.2 * torch.rand(B, R, G, generator=g)
    bearing = (torch.rand(B, R, G, generator=g) - 0.5) * 2 * math.pi
    owner = torch.randint(-1, R, (B, G), generator=g)
    ours = held_goal_speed(v, w, dist, bearing, owner, 0.25, 0.01, 0.1)
    theirs = [[held_one(float(v[b, r]), float(w[b, r]), dist[b, r].double().numpy(), bearing[b, r].double().numpy(),
                        owner[b].numpy(), r, 0.25, 0.01, 0.1) for r in range(R)] for b in range(B)]
    assert np.allclose(ours.numpy(), theirs, atol=1e-5)
    assert (ours != v).any()  # some commands were capped
