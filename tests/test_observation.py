import math

import pytest
import torch
from conftest import MAX, MID, empty_env, place, step


def test_goal_features_in_robot_frame_and_derivatives():
    env = empty_env(goals={"count": 2})
    obs = place(env, robots=[(1.0, 1.0, 0.0)], goals=[(2.0, 1.0), (1.0, 3.0)])
    g = obs["agents", "observation", "goals"][0, 0, 0]  # [4, G] newest frame
    assert g[0, :2].tolist() == pytest.approx([1.0, 2.0])
    assert g[1, :2].tolist() == pytest.approx([0.0, math.pi / 2])
    assert g[2:, :2].abs().max().item() == 0.0
    nxt = step(env, MAX, MID)
    g = nxt["agents", "observation", "goals"][0, 0, 0]
    assert g[0, 0].item() == pytest.approx(1.0 - 0.026, abs=1e-5)
    assert g[2, 0].item() == pytest.approx(-0.26, abs=1e-4)  # d(distance)/dt
    assert g[3, 0].item() == pytest.approx(0.0, abs=1e-4)
    # the second goal drifts behind the left shoulder: positive bearing rate
    expected = (math.atan2(2.0, -0.026) - math.pi / 2) / 0.1
    assert g[3, 1].item() == pytest.approx(expected, abs=1e-3)
    assert nxt["agents", "observation", "time"][0, 0, 0].item() == pytest.approx(0.1)


def test_turning_changes_bearing_rate():
    env = empty_env()
    place(env, robots=[(1.0, 1.0, 0.0)], goals=[(2.0, 1.0)])
    g = step(env, MID, MAX)["agents", "observation", "goals"][0, 0, 0]
    assert g[1, 0].item() == pytest.approx(-0.182, abs=1e-5)
    assert g[3, 0].item() == pytest.approx(-1.82, abs=1e-4)


def test_other_robots_view_and_masks():
    env = empty_env(robots={"count": 3}, goals={"count": 2})
    obs = place(env, robots=[(1.0, 1.0, 0.0), (4.0, 1.0, math.pi), (2.5, 4.0, 0.0)], goals=[(2.5, 1.0), (2.5, 2.5)])
    o = obs["agents", "observation"]
    goals, others = o["goals"][0, :, 0], o["others"][0, :, 0]  # [R, 4, G], [R, R-1, 4, G]
    # robot 0 sees robots 1, 2, 3 in that order; robot 1 sees 2, 3, 0
    assert torch.equal(others[0, 0], goals[1]) and torch.equal(others[0, 1], goals[2])
    assert torch.equal(others[1, 2], goals[0])
    assert o["other_mask"][0, 0].tolist() == [True, True, False]
    assert o["other_mask"][0, 1].tolist() == [True, False, True]
    assert others[0, 2].abs().sum() == 0  # slot 3 is inactive: zero
    assert o["goal_mask"][0, 0].tolist() == [True, True, False, False]
    assert goals[:, :, 2:].abs().sum() == 0  # inactive goals: zero
    assert goals[3].abs().sum() == 0 and o["lidar"][0, 3].abs().sum() == 0  # inactive robot: zero
    assert obs["agents", "active"][0, :, 0].tolist() == [True, True, True, False]


def test_history_is_newest_first_and_starts_filled():
    env = empty_env(observation={"history": 3})
    obs = place(env, robots=[(1.0, 1.0, 0.0)], goals=[(3.0, 1.0)])
    first = obs["agents", "observation", "goals"][0, 0]
    assert torch.equal(first[0], first[1]) and torch.equal(first[1], first[2])
    a = step(env, MAX, MID)["agents", "observation", "goals"][0, 0]
    b = step(env, MAX, MID)["agents", "observation", "goals"][0, 0]
    assert torch.equal(b[1], a[0]) and torch.equal(b[2], a[1])
    assert b[0, 0, 0].item() == pytest.approx(2.0 - 0.052, abs=1e-5)
    assert env.observation_spec["agents", "observation", "lidar"].shape[-3:] == (3, 2, 360)


def test_paper_preset_shapes():
    from mrta.envs import make_env

    env = make_env("paper", num_envs=2)
    o = env.observation_spec["agents", "observation"]
    assert o["goals"].shape[-3:] == (75, 4, 4)
    assert o["others"].shape[-4:] == (75, 3, 4, 4)
    assert o["lidar"].shape[-3:] == (75, 2, 360)
    assert o["time"].shape[-1:] == (1,)
    assert "goal_claimed" not in o.keys()


@pytest.mark.parametrize("hide", [False, True])
def test_hide_claimed_masks_a_claimed_goal_for_the_other_robots_only(hide):
    env = empty_env(robots={"count": 2}, goals={"count": 2}, observation={"hide_claimed": hide})
    place(env, robots=[(1.0, 1.0, 0.0), (3.0, 3.0, 0.0)], goals=[(1.2, 1.0), (4.5, 4.5)])
    nxt = step(env, [[MAX, MID, MID, MID]], MID)  # robot 0 claims goal 0
    assert nxt["agents", "claimed_goal"][0, 0, 0].item() == 0
    mask = nxt["agents", "observation", "goal_mask"][0]
    assert mask[0, :2].tolist() == [True, True]  # the owner still sees both
    assert mask[1, :2].tolist() == [not hide, True]


def test_tracked_movers_are_the_nearest_in_reach_in_the_robots_frame():
    from mrta.envs.observation import tracked_movers

    # robot 0 at the origin facing +y; robot 1 inactive. Movers: 1 m ahead moving to the
    # robot's right (+x in the world), 2 m to its right standing, 5 m away (surface beyond
    # reach 3.5 m), and an inactive one on top of it.
    robot_pos = torch.tensor([[[0.0, 0.0], [1.0, 1.0]]])
    robot_yaw = torch.tensor([[math.pi / 2, 0.0]])
    mov_pos = torch.tensor([[[2.0, 0.0], [0.0, 1.0], [5.0, 0.0], [0.1, 0.1]]])
    mov_vel = torch.tensor([[[0.0, 0.0], [0.2, 0.0], [0.0, 0.0], [0.0, 0.0]]])
    mov_r = torch.full((1, 4), 0.2)
    mov_active = torch.tensor([[True, True, True, False]])
    feats, mask = tracked_movers(robot_pos, robot_yaw, torch.tensor([[True, False]]), mov_pos, mov_vel, mov_r,
                                 mov_active, k=3, reach=3.5)
    assert feats.shape == (1, 2, 3, 4) and mask.tolist() == [[[True, True, False], [False, False, False]]]
    torch.testing.assert_close(feats[0, 0, 0], torch.tensor([1.0, 0.0, 0.0, -0.2]), atol=1e-6, rtol=0)  # ahead, moving right
    torch.testing.assert_close(feats[0, 0, 1], torch.tensor([0.0, -2.0, 0.0, 0.0]), atol=1e-6, rtol=0)  # to its right
    assert feats[0, 0, 2].abs().max() == 0 and feats[0, 1].abs().max() == 0
    # more tracks asked for than there are mover slots: the rest are padding
    feats, mask = tracked_movers(robot_pos, robot_yaw, torch.tensor([[True, True]]), mov_pos[:, :1], mov_vel[:, :1],
                                 mov_r[:, :1], mov_active[:, :1], k=2, reach=3.5)
    assert feats.shape == (1, 2, 2, 4) and mask.tolist() == [[[True, False], [True, False]]]


def test_env_observes_the_movers_it_simulates():
    from mrta.envs import make_env

    env = make_env("full", num_envs=4, **{"observation.movers": 2})
    td = env.reset()
    o, w = td["agents", "observation"], env.world
    assert o["movers"].shape == (4, 4, 2, 4) and o["mover_mask"].shape == (4, 4, 2)
    assert env.observation_spec["agents", "observation"].is_in(o)
    # an observed mover's centre, back in the world frame, is one of the movers
    b, r, k = o["mover_mask"].nonzero()[0].tolist()
    x, y = o["movers"][b, r, k, :2]
    c, s = w.robot_yaw[b, r].cos(), w.robot_yaw[b, r].sin()
    centre = w.robot_pos[b, r] + torch.stack((c * x - s * y, s * x + c * y))
    assert (w.mov_pos[b] - centre).norm(dim=-1).min() < 1e-5
    assert "movers" not in make_env("full", num_envs=1).reset()["agents", "observation"].keys()


def test_goal_assigned_is_the_teams_best_matching_of_driving_robots_to_free_goals():
    env = empty_env(robots={"count": 3}, goals={"count": 2}, observation={"assignment": True})
    # robots 0 and 1 share the nearest goal 0; the matching sends 1 to goal 1, robot 2 gets none
    obs = place(env, robots=[(1.4, 1.0, 0.0), (2.2, 1.0, 0.0), (4.5, 4.5, 0.0)], goals=[(1.5, 1.0), (4.0, 1.0)])
    assigned = obs["agents", "observation", "goal_assigned"][0]
    assert assigned[:3, :2].tolist() == [[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]]
    nxt = step(env, [[MAX, MID, MID, MID]], MID)  # robot 0 claims goal 0 and parks
    assert nxt["agents", "claimed_goal"][0, 0, 0].item() == 0
    assert nxt["agents", "observation", "goal_assigned"][0, :3, :2].tolist() == [[0.0, 0.0], [0.0, 1.0], [0.0, 0.0]]


def test_goal_assigned_has_the_smallest_summed_distance_in_the_full_scene():
    from scipy.optimize import linear_sum_assignment

    from mrta.envs import make_env

    env = make_env("full", num_envs=16, observation={"assignment": True})
    env.set_seed(3)
    td = env.rollout(30, break_when_any_done=False)["next"]
    dist = td["agents", "observation", "goals"][..., 0, 0, :]  # [B, T, R, G] newest frame's distances
    assigned = td["agents", "observation", "goal_assigned"]
    free = td["agents", "observation", "goal_mask"].any(2) & (td["agents", "observation", "goal_claimed"].amax(2) == 0)
    driving = td["agents", "active"].squeeze(-1)
    checked = 0
    for b in range(16):
        for t in range(30):
            r, g = driving[b, t].nonzero().view(-1).numpy(), free[b, t].nonzero().view(-1).numpy()
            if len(r) == 0 or len(g) == 0:
                continue
            cost = dist[b, t].numpy()[r][:, g]
            best = cost[linear_sum_assignment(cost)].sum()
            got = (assigned[b, t] * dist[b, t]).sum().item()
            assert got == pytest.approx(best, abs=1e-4)
            assert assigned[b, t].sum().item() == min(len(r), len(g))
            checked += 1
    assert checked > 100
