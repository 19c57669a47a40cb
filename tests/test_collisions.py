import math

import pytest
from conftest import MAX, MID, empty_env, place, step

from mrta.envs import CONTACT_CAUSES


def drive_until(env, n=40, linear=MAX):
    for k in range(n):
        nxt = step(env, linear, MID)
        if nxt["agents", "collision"][0, 0].item():
            return k, nxt
    return None, nxt


@pytest.mark.parametrize(
    "kwargs",
    [
        {"robots": [(0.5, 2.5, math.pi)]},  # into the west wall
        {"robots": [(4.5, 2.5, 0.0)]},  # east wall
        {"robots": [(2.5, 0.5, -math.pi / 2)]},  # south wall
        {"robots": [(1.0, 2.5, 0.0)], "circle": (1.9, 2.5, 0.3)},
        {"robots": [(1.0, 2.5, 0.0)], "box": (1.9, 2.5, 0.2, 0.4, 0.3)},
        {"robots": [(1.0, 2.5, 0.0)], "moving": (1.8, 2.5, 0.2, -0.2, 0.0)},
    ],
)
def test_robot_collides_and_episode_ends(kwargs):
    env = empty_env()
    place(env, goals=[(4.0, 4.5)], **kwargs)
    k, nxt = drive_until(env)
    assert k is not None, "no collision reported"
    assert nxt["agents", "reward"][0, 0, 0].item() == -100.0
    assert nxt["agents", "reward_terms", "collision"][0, 0, 0].item() == -100.0
    assert nxt["done"][0, 0] and nxt["terminated"][0, 0] and not nxt["truncated"][0, 0]


@pytest.mark.parametrize(
    ("kwargs", "linear", "cause", "struck"),
    [
        ({"robots": [(0.5, 2.5, math.pi)]}, MAX, "wall", False),  # drives into the west wall
        ({"robots": [(1.0, 2.5, 0.0)], "circle": (1.9, 2.5, 0.3)}, MAX, "static_obstacle", False),
        ({"robots": [(1.0, 2.5, 0.0)], "box": (1.9, 2.5, 0.2, 0.4, 0.3)}, MAX, "static_obstacle", False),
        ({"robots": [(1.0, 2.5, 0.0)], "moving": (1.8, 2.5, 0.2, -0.2, 0.0)}, MAX, "moving_obstacle", False),
        ({"robots": [(1.0, 2.5, 0.0)], "moving": (1.8, 2.5, 0.2, -0.2, 0.0)}, MID, "moving_obstacle", True),  # standing
        ({"robots": [(1.0, 2.5, math.pi)], "moving": (1.8, 2.5, 0.2, -0.4, 0.0)}, 12, "moving_obstacle", True),  # fleeing
    ],
)
def test_collision_cause_names_what_was_hit_and_who_moved(kwargs, linear, cause, struck):
    env = empty_env()
    place(env, goals=[(4.0, 4.5)], **kwargs)
    k, nxt = drive_until(env, n=60, linear=linear)
    assert k is not None, "no collision reported"
    assert CONTACT_CAUSES[nxt["agents", "collision_cause"][0, 0, 0].item()] == cause
    assert nxt["agents", "collision_struck"][0, 0, 0].item() is struck


def test_collision_cause_robot_robot_and_none_otherwise():
    env = empty_env(robots={"count": 2}, goals={"count": 2})
    place(env, robots=[(2.0, 2.5, 0.0), (3.0, 2.5, math.pi)], goals=[(0.5, 0.5), (4.5, 4.5)])
    for _ in range(30):
        nxt = step(env, [MAX, MID, MID, MID], MID)  # robot 0 drives into robot 1, which stands
        if nxt["agents", "collision"][0, :2].any():
            break
        assert nxt["agents", "collision_cause"].eq(0).all()  # no collision: code 0 ("none")
    assert [CONTACT_CAUSES[c] for c in nxt["agents", "collision_cause"][0, :2, 0].tolist()] == ["robot", "robot"]
    assert nxt["agents", "collision_struck"][0, :2, 0].tolist() == [False, True]


def test_collision_happens_at_contact_distance():
    env = empty_env()
    place(env, robots=[(1.0, 2.5, 0.0)], goals=[(4.0, 4.5)], circle=(2.0, 2.5, 0.3))
    drive_until(env)
    gap = 2.0 - env.world.robot_pos[0, 0, 0].item() - 0.3 - 0.2  # free distance left at contact
    assert -0.026 <= gap <= 0.0  # stopped within one control step of the surface


def test_robot_robot_collision_hits_both():
    env = empty_env(robots={"count": 2}, goals={"count": 2})
    place(env, robots=[(2.0, 2.5, 0.0), (3.0, 2.5, math.pi)], goals=[(0.5, 0.5), (4.5, 4.5)])
    for _ in range(30):
        nxt = step(env, MAX, MID)
        if nxt["agents", "collision"][0, :2].any():
            break
    assert nxt["agents", "collision"][0, :2, 0].tolist() == [True, True]
    assert nxt["agents", "reward"][0, :2, 0].tolist() == [-100.0, -100.0]
    assert nxt["done"].item()


def test_end_agent_rule_parks_only_the_collider():
    env = empty_env(robots={"count": 2}, goals={"count": 2}, episode={"collision_rule": "end_agent"})
    place(env, robots=[(0.5, 2.5, math.pi), (2.5, 1.0, 0.0)], goals=[(4.5, 4.5), (4.0, 4.0)])
    nxt = None
    for _ in range(20):
        nxt = step(env, MAX, MID)
        if nxt["agents", "collision"][0, 0].item():
            break
    assert nxt["agents", "collision"][0, 0].item()
    assert not nxt["done"].item()
    assert nxt["agents", "done"][0, :2, 0].tolist() == [True, False]
    parked = env.world.robot_pos[0, 0].clone()
    nxt = step(env, MAX, MID)
    assert env.world.robot_pos[0, 0].tolist() == parked.tolist()  # stays parked
    assert nxt["agents", "reward"][0, 0, 0].item() == 0.0  # no reward once done
    assert not nxt["agents", "active"][0, 0, 0].item()


def test_moving_obstacle_bounces_off_walls_and_obstacles():
    env = empty_env()
    place(env, robots=[(0.5, 0.5, 0.0)], goals=[(4.5, 4.5)], moving=(4.5, 2.5, 0.2, 0.5, 0.0), circle=(2.0, 2.5, 0.3))
    xs = []
    for _ in range(200):
        step(env)
        xs.append(env.world.mov_pos[0, 0, 0].item())
    assert max(xs) <= 5.0 - 0.2 + 1e-6  # never through the east wall
    assert min(xs) >= 2.0 + 0.3 + 0.2 - 0.06  # reflected by the cylinder, at most one step deep
    assert env.world.mov_vel[0, 0].norm().item() == pytest.approx(0.5, rel=1e-5)


def test_episode_collision_cause_keeps_what_each_robot_first_hit_until_the_episode_ends():
    """Under end_agent a crashed robot parks and the episode goes on: its step-wise
    collision_cause returns to 0, the latched episode_collision_cause keeps "wall" (what
    training statistics and evaluation count) until the next reset clears it."""
    env = empty_env(robots={"count": 2}, goals={"count": 2}, episode={"collision_rule": "end_agent"})
    place(env, robots=[(0.5, 2.5, math.pi), (2.5, 2.5, 0.0)], goals=[(4.0, 4.5), (4.5, 0.5)])
    k, nxt = drive_until(env)
    assert k is not None and not nxt["done"].any()
    wall = CONTACT_CAUSES.index("wall")
    assert nxt["agents", "episode_collision_cause"][0, :2, 0].tolist() == [wall, 0]
    nxt = step(env, MID, MID)
    assert nxt["agents", "collision_cause"][0, 0, 0].item() == 0  # parked: no new contact
    assert nxt["agents", "episode_collision_cause"][0, :2, 0].tolist() == [wall, 0]
    assert env.reset()["agents", "episode_collision_cause"].eq(0).all()
