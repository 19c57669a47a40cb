"""The episode rules as pure functions of the arena state's groups (mrta/envs/rules.py), on
hand-made states."""

import torch

from mrta.envs.rules import claim_goals, episode_end, goal_fraction, record_collisions, relayout
from mrta.envs.scenario_sections import Goals as GoalsSpec
from mrta.envs.state import Episode, Goals, Robots

T, F = True, False


def robots(pos=None, active=None, done=None) -> Robots:
    """Robots of ``[B, R]`` slots from the fields a rule reads; the others zero."""
    ref = pos[..., 0] if pos is not None else active
    B, R = ref.shape
    pos = torch.zeros(B, R, 2) if pos is None else pos
    active = torch.ones(B, R, dtype=torch.bool) if active is None else active
    done = torch.zeros(B, R, dtype=torch.bool) if done is None else done
    return Robots(pos=pos, yaw=torch.zeros(B, R), active=active, done=done, cmd=torch.zeros(B, R, 2),
                  cause=torch.zeros(B, R, dtype=torch.long), batch_size=[B])


def goals(owner, pos=None) -> Goals:
    B, G = owner.shape
    pos = torch.zeros(B, G, 2) if pos is None else pos
    return Goals(pos=pos, active=torch.ones(B, G, dtype=torch.bool), owner=owner, batch_size=[B])


def episode(B=1, time=1.0, t_max=120.0, end_episode=True) -> Episode:
    full = lambda v: torch.as_tensor(v).expand(B).clone()  # noqa: E731
    return Episode(time=full(time), since_layout=torch.zeros(B, dtype=torch.long), last_success=full(F),
                   collision=full(F), has_layout=full(T), arena_size=full(5.0), t_max=full(t_max),
                   end_episode=full(end_episode), tolerance=full(0.25), stage_id=torch.zeros(B, dtype=torch.long),
                   batch_size=[B])


def test_the_closer_robot_wins_a_goal_both_reach_and_ties_go_to_the_lower_slot():
    r = robots(torch.tensor([[[0.0, 0.1], [0.0, -0.05], [0.0, 0.05], [3.0, 3.0]]]))  # robot 1 closest to goal 0
    g = goals(torch.full((1, 2), -1), torch.tensor([[[0.0, 0.0], [3.0, 3.1]]]))
    c = claim_goals(r, g, episode(), torch.ones(1, 4, dtype=torch.bool))
    assert c.owner.tolist() == [[1, 3]]
    assert c.claimed.tolist() == [[F, T, F, T]]
    assert c.occupied.tolist() == [[T, F, T, F]]  # within tolerance of a goal robot 1 now holds
    tie = claim_goals(robots(torch.tensor([[[0.1, 0.0], [-0.1, 0.0]]])), goals(torch.full((1, 1), -1)), episode(),
                      torch.ones(1, 2, dtype=torch.bool))
    assert tie.owner.tolist() == [[0]]


def test_a_held_goal_or_a_parked_robot_claims_nothing():
    r = robots(torch.tensor([[[0.0, 0.0], [1.0, 0.0]]]))
    g = goals(torch.tensor([[1, -1]]), torch.tensor([[[0.0, 0.0], [1.0, 0.0]]]))  # goal 0 held by robot 1
    c = claim_goals(r, g, episode(), torch.tensor([[T, F]]))  # robot 1 not driving
    assert c.owner.tolist() == [[1, -1]] and not c.claimed.any() and c.occupied.tolist() == [[T, F]]


def test_a_collision_ends_the_episode_or_only_the_robot_by_the_rule():
    collided = torch.tensor([[T, F], [T, F]])
    end = episode_end(robots(active=torch.ones(2, 2, dtype=torch.bool)), goals(torch.full((2, 2), -1)),
                      episode(2, end_episode=[T, F]), torch.zeros(2, 2, dtype=torch.bool), collided)
    assert end.terminated.tolist() == [T, F]  # end_episode / end_agent
    assert end.robot_done.tolist() == [[F, F], [T, F]]
    assert not end.success.any() and not end.truncated.any()


def test_success_when_every_claimable_goal_is_held_and_timeouts_truncate():
    r = robots(active=torch.tensor([[T, F]]))  # one robot, two goals: one goal is enough
    none = torch.zeros(1, 2, dtype=torch.bool)
    end = episode_end(r, goals(torch.tensor([[0, -1]])), episode(time=5.0), torch.tensor([[T, F]]), none)
    assert end.success.tolist() == [T] and end.terminated.tolist() == [T]
    late = episode_end(r, goals(torch.full((1, 2), -1)), episode(time=120.0), none, none)
    assert late.truncated.tolist() == [T] and late.terminated.tolist() == [F]


def test_a_collision_in_the_step_of_the_last_claim_is_no_success():
    r = robots(active=torch.ones(1, 3, dtype=torch.bool))  # three robots, two goals: two claims fill them
    g = goals(torch.tensor([[0, 1]]))
    claimed, collided = torch.tensor([[F, T, F]]), torch.tensor([[F, F, T]])  # the robot left over crashes meanwhile
    end = episode_end(r, g, episode(time=9.0), claimed, collided)
    assert end.success.tolist() == [F] and end.terminated.tolist() == [T]
    agent = episode_end(r, g, episode(time=9.0, end_episode=False), claimed, collided)
    assert agent.success.tolist() == [T]  # under end_agent the collision ends only that robot


def test_the_collision_record_keeps_each_robots_first_cause():
    r = robots(active=torch.ones(2, 3, dtype=torch.bool))
    r.cause = torch.tensor([[2, 0, 0], [0, 0, 0]])  # robot 0 of arena 0 hit a static obstacle earlier
    ep = episode(2)
    ep.collision = torch.tensor([T, F])
    rec = record_collisions(r, ep, torch.tensor([[T, T, F], [F, F, F]]), torch.tensor([[3, 1, 0], [0, 0, 0]]))
    assert rec.cause.tolist() == [[2, 1, 0], [0, 0, 0]]
    assert rec.collision.tolist() == [T, F]
    rec = record_collisions(r, episode(2), torch.tensor([[F, F, F], [F, F, T]]), torch.tensor([[0, 0, 0], [0, 0, 4]]))
    assert rec.collision.tolist() == [F, T] and rec.cause[1].tolist() == [0, 0, 4]


def test_goal_fraction_counts_robots_holding_a_goal_over_the_active_goals():
    claimed = torch.tensor([[-1, 0, 2, -1], [1, 0, 2, 3], [-1, -1, -1, -1]])
    goals = torch.tensor([3, 4, 0])
    assert torch.allclose(goal_fraction(claimed, goals), torch.tensor([2 / 3, 1.0, 0.0]))


def test_a_new_layout_by_the_resample_rule_and_always_on_a_first_or_new_stage_episode():
    # arenas: on layout for 1 episode after a success; 4 episodes after a failure; no layout
    # yet; a stage change
    ep = episode(B=4)
    ep.since_layout = torch.tensor([1, 4, 0, 0])
    ep.last_success = torch.tensor([T, F, F, F])
    ep.has_layout = torch.tensor([T, T, F, T])
    ep.stage_id = torch.tensor([0, 0, 0, 1])
    for rule, new in [("on_success", [T, F, T, T]), ("every_n_episodes", [F, T, T, T]), ("every_episode", [T, T, T, T])]:
        got = relayout(GoalsSpec(resample=rule, resample_every=5), ep, stage_id=0)
        assert got.new.tolist() == new, rule
        assert got.since_layout.tolist() == [0 if n else k + 1 for n, k in zip(new, [1, 4, 0, 0], strict=True)], rule
