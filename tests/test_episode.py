import math

import pytest
import torch
from conftest import MAX, MID, act, empty_env, place, step


def test_reaching_a_goal_claims_it_and_ends_a_single_robot_episode():
    env = empty_env()
    place(env, robots=[(1.0, 1.0, 0.0)], goals=[(1.5, 1.0)])
    for _ in range(20):
        nxt = step(env, MAX, MID)
        if nxt["done"].item():
            break
    assert nxt["agents", "reward"][0, 0, 0].item() == 100.0
    assert nxt["agents", "reward_terms", "goal"][0, 0, 0].item() == 100.0
    assert nxt["agents", "reached_goal"][0, 0, 0].item()
    assert nxt["success"].item() and nxt["terminated"].item() and not nxt["truncated"].item()
    assert nxt["agents", "claimed_goal"][0, 0, 0].item() == 0
    assert 1.5 - env.world.robot_pos[0, 0, 0].item() <= 0.25


def test_parked_robot_stays_and_is_an_obstacle():
    env = empty_env(robots={"count": 2}, goals={"count": 2})
    place(env, robots=[(1.0, 1.0, 0.0), (1.2, 3.0, -math.pi / 2)], goals=[(1.25, 1.0), (4.5, 4.5)])
    nxt = step(env, [[MAX, MID, MID, MID]], MID)  # robot 0 reaches its goal in one step
    assert nxt["agents", "reached_goal"][0, :2, 0].tolist() == [True, False]
    assert nxt["agents", "done"][0, :2, 0].tolist() == [True, False]
    assert not nxt["done"].item()
    parked = env.world.robot_pos[0, 0].clone()
    for _ in range(80):  # robot 1 drives straight down into the parked robot
        nxt = step(env, MAX, MID)
        if nxt["done"].item():
            break
    assert torch.equal(env.world.robot_pos[0, 0], parked)
    assert nxt["agents", "collision"][0, :2, 0].tolist() == [False, True]
    assert nxt["agents", "reward"][0, :2, 0].tolist() == [0.0, -100.0]


def test_reaching_an_occupied_goal_gives_zero_and_goes_on():
    env = empty_env(robots={"count": 2}, goals={"count": 2, "tolerance": 0.5})
    place(env, robots=[(2.0, 2.5, 0.0), (2.5, 3.1, -math.pi / 2)], goals=[(2.5, 2.5), (4.5, 0.5)])
    nxt = step(env, [[MAX, MID, MID, MID]], MID)
    assert nxt["agents", "reached_goal"][0, 0, 0].item()
    rewards = []
    for _ in range(6):
        nxt = step(env, [[MID, MAX, MID, MID]], MID)
        rewards.append(nxt["agents", "reward"][0, 1, 0].item())
    d = (env.world.robot_pos[0, 1] - torch.tensor([2.5, 2.5])).norm().item()
    assert d < 0.5  # robot 1 is within tolerance of the goal robot 0 holds
    assert rewards[-1] == 0.0 and rewards[0] != 0.0
    assert not nxt["agents", "done"][0, 1, 0].item() and not nxt["done"].item()


def test_simultaneous_arrival_goes_to_the_closer_robot():
    env = empty_env(robots={"count": 2}, goals={"count": 2})
    place(env, robots=[(2.0, 2.5, 0.0), (2.5, 2.96, -math.pi / 2)], goals=[(2.5, 2.5), (4.5, 0.5)])
    # after one step robot 0 is 0.474 away, robot 1 is 0.234 away: robot 1 wins
    env.world.tolerance[:] = 0.5
    nxt = step(env, MAX, MID)
    assert nxt["agents", "reached_goal"][0, :2, 0].tolist() == [False, True]
    assert env.world.goal_owner[0, 0].item() == 1


def test_truncation_at_t_max():
    env = empty_env(episode={"t_max": 1.0})
    place(env, robots=[(2.5, 2.5, 0.0)], goals=[(0.5, 0.5)])
    for k in range(10):
        nxt = step(env)
        assert nxt["done"].item() == (k == 9)
    assert nxt["truncated"].item() and not nxt["terminated"].item()
    assert nxt["agents", "truncated"][0, 0, 0].item() and not nxt["agents", "terminated"][0, 0, 0].item()
    assert nxt["agents", "terminated"][0, 1:, 0].all()  # inactive slots are always terminated


def test_collision_under_end_episode_terminates_everyone():
    env = empty_env(robots={"count": 2}, goals={"count": 2})
    place(env, robots=[(0.22, 2.5, math.pi), (2.5, 2.5, 0.0)], goals=[(4.5, 4.5), (4.0, 4.0)])
    nxt = step(env, MAX, MID)
    assert nxt["agents", "collision"][0, :2, 0].tolist() == [True, False]
    assert nxt["terminated"].item()
    assert nxt["agents", "terminated"][0, :, 0].all()


def test_episode_collision_latches_until_the_next_reset_under_end_agent():
    """Under end_agent the crashed robot parks and the episode goes on; the root
    ``episode_collision`` (what every outcome rate counts) stays set until the next reset."""
    env = empty_env(robots={"count": 2}, goals={"count": 2}, episode={"collision_rule": "end_agent"})
    place(env, robots=[(0.22, 2.5, math.pi), (2.5, 2.5, 0.0)], goals=[(4.5, 4.5), (4.0, 4.0)])
    nxt = step(env, MAX, MID)
    assert nxt["agents", "collision"][0, 0, 0] and nxt["episode_collision"].item() and not nxt["done"].item()
    nxt = step(env, MID, MID)
    assert not nxt["agents", "collision"].any() and nxt["episode_collision"].item()
    assert not env.reset()["episode_collision"].item()


def test_partial_reset_touches_only_done_arenas():
    env = empty_env(num_envs=3)
    for b in range(3):
        place(env, robots=[(2.5, 2.5, 0.0)], goals=[(0.5, 0.5)], b=b)
    env.world.robot_pos[1, 0] = torch.tensor([0.21, 2.5])  # arena 1 backs into the west wall
    env.refresh()
    for _ in range(3):
        step(env)
    before, t_before = env.world.robot_pos.clone(), env.world.time.clone()
    out, nxt = env.step_and_maybe_reset(act(env, 0, MID))
    assert out["next", "done"][:, 0].tolist() == [False, True, False]
    assert torch.allclose(env.world.robot_pos[[0, 2], 0], before[[0, 2], 0] + torch.tensor([-0.026, 0.0]), atol=1e-6)
    assert not torch.allclose(env.world.robot_pos[1], before[1], atol=0.1)  # respawned
    assert env.world.time.tolist() == pytest.approx([t_before[0].item() + 0.1, 0.0, t_before[2].item() + 0.1])
    assert not nxt["done"].any()
    assert nxt["agents", "observation", "time"][:, 0, 0].tolist() == pytest.approx([0.4, 0.0, 0.4])


def test_same_seed_same_episode():
    from mrta.envs import make_env

    def run(seed):
        env = make_env("full", num_envs=4)
        env.set_seed(seed)
        g = torch.Generator().manual_seed(123)
        env.reset()
        outs = []
        for _ in range(40):
            a = env.full_action_spec.zero()
            for k in ("linear", "angular"):
                a["agents", "action", k] = torch.randint(0, 17, (4, 4), generator=g)
            env.step_and_maybe_reset(a)
            outs.append(env.world.robot_pos.clone())
        return torch.stack(outs), env.world.goal_pos.clone()

    a, ga = run(7)
    b, gb = run(7)
    c, _ = run(8)
    assert torch.equal(a, b) and torch.equal(ga, gb)
    assert not torch.equal(a, c)


@pytest.mark.parametrize("policy, n", [("every_episode", 1), ("every_n_episodes", 3)])
def test_goal_resampling_policies(policy, n):
    env = empty_env(goals={"resample": policy, "resample_every": 3})
    env.world.robot_yaw[:] = 0.0
    seen = [env.world.goal_pos[0, 0].clone()]
    for _ in range(6):
        env.reset()
        seen.append(env.world.goal_pos[0, 0].clone())
    changes = [not torch.equal(a, b) for a, b in zip(seen, seen[1:], strict=False)]
    if n == 1:
        assert all(changes)
    else:
        assert changes == [False, False, True, False, False, True]


def test_goals_stay_until_success_under_on_success():
    env = empty_env(goals={"resample": "on_success"})
    g0 = env.world.goal_pos[0, 0].clone()
    env.reset()
    assert torch.equal(env.world.goal_pos[0, 0], g0)  # no success: same goals
    env.world.last_success[:] = True
    env.reset()
    assert not torch.equal(env.world.goal_pos[0, 0], g0)


def test_step_output_survives_the_partial_reset_that_follows_it():
    """A collector reads a step's "next" after step_and_maybe_reset: the reset must not edit it."""
    env = empty_env(num_envs=2, observation={"history": 2})
    place(env, robots=[(1.0, 1.0, 0.0)], goals=[(1.27, 1.0)], b=0)  # one full-speed step from its goal
    place(env, robots=[(2.5, 2.5, 0.0)], goals=[(0.5, 0.5)], b=1)
    for _ in range(2):
        step(env, MID, MID)
    out, nxt = env.step_and_maybe_reset(act(env, MAX, MID))
    terminal = out["next"]
    assert terminal["success"][:, 0].tolist() == [True, False]
    assert terminal["agents", "observation", "time"][0, 0, 0].item() == pytest.approx(0.3)
    assert terminal["done"][:, 0].tolist() == [True, False]
    assert terminal["agents", "observation", "goals"][0, 0, 0, 0, 0].item() == pytest.approx(0.27 - 0.026, abs=1e-5)
    assert terminal["agents", "slot_active"][0, 0, 0].item()
    assert nxt["agents", "observation", "time"][0, 0, 0].item() == 0.0  # the new episode
