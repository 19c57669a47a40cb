"""The episode rules as pure functions (mrta/envs/rules.py), on hand-made states."""

import torch

from mrta.envs.rules import claim_goals, episode_end


def test_the_closer_robot_wins_a_goal_both_reach_and_ties_go_to_the_lower_slot():
    robots = torch.tensor([[[0.0, 0.1], [0.0, -0.05], [0.0, 0.05], [3.0, 3.0]]])  # robot 1 closest to goal 0
    goals = torch.tensor([[[0.0, 0.0], [3.0, 3.1]]])
    c = claim_goals(robots, goals, torch.ones(1, 2, dtype=torch.bool), torch.full((1, 2), -1), torch.tensor([0.25]),
                    torch.ones(1, 4, dtype=torch.bool))
    assert c.owner.tolist() == [[1, 3]]
    assert c.claimed.tolist() == [[False, True, False, True]]
    assert c.occupied.tolist() == [[True, False, True, False]]  # within tolerance of a goal robot 1 now holds
    tie = claim_goals(torch.tensor([[[0.1, 0.0], [-0.1, 0.0]]]), torch.zeros(1, 1, 2), torch.ones(1, 1, dtype=torch.bool),
                      torch.full((1, 1), -1), torch.tensor([0.25]), torch.ones(1, 2, dtype=torch.bool))
    assert tie.owner.tolist() == [[0]]


def test_a_held_goal_or_a_parked_robot_claims_nothing():
    robots = torch.tensor([[[0.0, 0.0], [1.0, 0.0]]])
    goals = torch.tensor([[[0.0, 0.0], [1.0, 0.0]]])
    c = claim_goals(robots, goals, torch.ones(1, 2, dtype=torch.bool), torch.tensor([[1, -1]]), torch.tensor([0.25]),
                    torch.tensor([[True, False]]))  # goal 0 held by robot 1; robot 1 not driving
    assert c.owner.tolist() == [[1, -1]] and not c.claimed.any() and c.occupied.tolist() == [[True, False]]


def test_a_collision_ends_the_episode_or_only_the_robot_by_the_rule():
    active, done = torch.ones(2, 2, dtype=torch.bool), torch.zeros(2, 2, dtype=torch.bool)
    collided = torch.tensor([[True, False], [True, False]])
    end = episode_end(active, done, torch.ones(2, 2, dtype=torch.bool), torch.full((2, 2), -1),
                      torch.zeros(2, 2, dtype=torch.bool), collided, torch.tensor([True, False]),
                      torch.tensor([1.0, 1.0]), torch.tensor([120.0, 120.0]))
    assert end.terminated.tolist() == [True, False]  # end_episode / end_agent
    assert end.robot_done.tolist() == [[False, False], [True, False]]
    assert not end.success.any() and not end.truncated.any()


def test_success_when_every_claimable_goal_is_held_and_timeouts_truncate():
    active = torch.tensor([[True, False]])  # one robot, two goals: one goal is enough
    end = episode_end(active, torch.zeros(1, 2, dtype=torch.bool), torch.ones(1, 2, dtype=torch.bool),
                      torch.tensor([[0, -1]]), torch.tensor([[True, False]]), torch.zeros(1, 2, dtype=torch.bool),
                      torch.tensor([True]), torch.tensor([5.0]), torch.tensor([120.0]))
    assert end.success.tolist() == [True] and end.terminated.tolist() == [True]
    late = episode_end(active, torch.zeros(1, 2, dtype=torch.bool), torch.ones(1, 2, dtype=torch.bool),
                       torch.full((1, 2), -1), torch.zeros(1, 2, dtype=torch.bool), torch.zeros(1, 2, dtype=torch.bool),
                       torch.tensor([True]), torch.tensor([120.0]), torch.tensor([120.0]))
    assert late.truncated.tolist() == [True] and late.terminated.tolist() == [False]


def test_a_collision_in_the_step_of_the_last_claim_is_no_success():
    active = torch.ones(1, 3, dtype=torch.bool)  # three robots, two goals: two claims fill them
    owner = torch.tensor([[0, 1]])
    collided = torch.tensor([[False, False, True]])  # the robot left over crashes meanwhile
    args = (torch.ones(1, 2, dtype=torch.bool), owner, torch.tensor([[False, True, False]]), collided)
    end = episode_end(active, torch.zeros(1, 3, dtype=torch.bool), *args, torch.tensor([True]), torch.tensor([9.0]),
                      torch.tensor([120.0]))
    assert end.success.tolist() == [False] and end.terminated.tolist() == [True]
    agent = episode_end(active, torch.zeros(1, 3, dtype=torch.bool), *args, torch.tensor([False]), torch.tensor([9.0]),
                        torch.tensor([120.0]))
    assert agent.success.tolist() == [True]  # under end_agent the collision ends only that robot
