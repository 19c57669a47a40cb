import math

import pytest
import torch
from conftest import MAX, MID, empty_env, place, step

from mrta.envs import ScenarioError, load_scenario, make_env
from mrta.envs.matching import assign_goals
from mrta.envs.rewards import (
    RewardInputs,
    assigned_progress_term,
    distance_term,
    heading_term,
    mover_gap_term,
    obstacle_term,
    others_term,
    progress_term,
    time_term,
)


def inputs(**kw):
    """One environment, two robots, two goals; robot 0 targets goal 0."""
    base = dict(
        dist=torch.tensor([[[1.0, 3.0], [1.0, 2.0]]]),
        bearing=torch.tensor([[[math.pi / 3, 0.0], [0.0, 0.0]]]),
        dist0=torch.tensor([[[2.0, 3.0], [2.0, 2.5]]]),
        prev_dist=torch.tensor([[[1.1, 3.0], [1.0, 2.0]]]),
        target=torch.tensor([[0, 0]]),
        has_target=torch.tensor([[True, True]]),
        lidar_min=torch.tensor([[1.0, 0.1]]),
        robot_active=torch.tensor([[True, True]]),
        time=torch.tensor([60.0]),
        t_max=torch.tensor([120.0]),
        control_period=0.1,
        claimable=torch.tensor([[True, True]]),
        goal_owner=torch.tensor([[-1, -1]]),
        driving=torch.tensor([[True, True]]),
        mover_gap=torch.tensor([[0.25, torch.inf]]),
    )
    base.update(kw)
    return RewardInputs(**base)


def test_eq4_distance():
    assert distance_term(inputs())[0, 0].item() == pytest.approx(7 * 0.05**0.5)


def test_eq5_heading():
    assert heading_term(inputs())[0, 0].item() == pytest.approx(0.5)


def test_eq6_obstacle():
    r = obstacle_term(inputs())[0]
    assert r.tolist() == pytest.approx([0.76, 2.46 * -1 + 0.76])
    assert obstacle_term(inputs(), clip_max=0.0)[0, 0].item() == 0.0


def test_eq7_others():
    # robot 1 (the only other) is 1.0 from robot 0's target now, 2.0 at the start
    assert others_term(inputs())[0, 0].item() == pytest.approx(0.5 * math.log10(0.5))
    tiny = inputs(dist=torch.tensor([[[1.0, 3.0], [1e-9, 2.0]]]))
    assert others_term(tiny)[0, 0].item() == pytest.approx(0.5 * math.log10(0.5e-9), abs=1e-4)
    assert others_term(tiny, floor=-2.0)[0, 0].item() == -2.0
    alone = inputs(robot_active=torch.tensor([[True, False]]))
    assert others_term(alone)[0, 0].item() == 0.0


def test_eq8_time_both_readings():
    assert time_term(inputs())[0, 0].item() == pytest.approx(-0.5)
    assert time_term(inputs(), mode="printed")[0, 0].item() == 0.0


def test_progress():
    assert progress_term(inputs())[0, 0].item() == pytest.approx(1.0)


def test_mover_gap_term():
    assert mover_gap_term(inputs())[0].tolist() == pytest.approx([-0.75, 0.0])
    assert mover_gap_term(inputs(), margin=0.5)[0].tolist() == pytest.approx([-0.5, 0.0])
    touching = inputs(mover_gap=torch.tensor([[-0.01, 2.0]]))
    assert mover_gap_term(touching)[0].tolist() == [-1.0, 0.0]
    with pytest.raises(ScenarioError, match="margin"):
        mover_gap_term(inputs(), margin=0.0)


def test_mover_gap_is_measured_surface_to_surface():
    env = empty_env(reward={"terms": {"mover_gap": {"weight": 1.0, "margin": 1.0}}})
    gap = lambda td: td["agents", "reward_terms", "mover_gap"][0, 0, 0].item()  # noqa: E731
    # centres 0.8 m apart, radii 0.2 + 0.2: a 0.4 m gap -> -0.6
    place(env, robots=[(1.0, 1.0, 0.0)], goals=[(4.0, 1.0)], moving=(1.0, 1.8, 0.2, 0.0, 0.0))
    assert gap(step(env)) == pytest.approx(-0.6, abs=1e-5)
    place(env, robots=[(1.0, 1.0, 0.0)], goals=[(4.0, 1.0)], moving=(1.0, 3.0, 0.2, 0.0, 0.0))
    assert gap(step(env)) == 0.0  # 1.6 m clear
    place(env, robots=[(1.0, 1.0, 0.0)], goals=[(4.0, 1.0)])  # no mover
    assert gap(step(env)) == 0.0


def test_parts_sum_to_reward_and_weights_apply():
    """Each part is its term times its weight: the same episodes and actions under the default
    weights read half the distance part and twice the obstacle part; the parts sum to the reward."""
    from mrta.envs.actions import ACTION_BINS

    weighted = make_env("full", num_envs=4, reward={"terms": {"distance": {"weight": 2.0}, "obstacle": {"weight": 0.5}}})
    plain = make_env("full", num_envs=4)
    envs = (weighted, plain)
    for env in envs:
        env.set_seed(1)
    tds = [env.reset() for env in envs]
    g = torch.Generator().manual_seed(0)
    R = weighted.spec.robots.slots
    obstacle = 0.0
    for _ in range(30):
        lin, ang = (torch.randint(0, ACTION_BINS, (4, R), generator=g) for _ in range(2))
        parts = []
        for i, env in enumerate(envs):
            tds[i]["agents", "action", "linear"], tds[i]["agents", "action", "angular"] = lin, ang
            out, tds[i] = env.step_and_maybe_reset(tds[i])
            parts.append(out["next", "agents", "reward_terms"])
            total = sum(parts[-1][k] for k in parts[-1].keys())
            assert torch.allclose(total, out["next", "agents", "reward"], atol=1e-5)
        mine, ref = parts
        assert set(mine.keys()) == {"distance", "obstacle", "goal", "occupied_goal", "collision"}
        for k, weight in (("distance", 2.0), ("obstacle", 0.5), ("goal", 1.0), ("collision", 1.0)):
            assert torch.allclose(mine[k], weight * ref[k], atol=1e-6), k
        obstacle += float(ref["obstacle"].abs().sum())
    assert obstacle > 0  # some robot came near an obstacle: the weight was tested on non-zero terms


def _claim_on_a_line(**reward):
    """Robot 0 at x = 1.2 stands within tolerance of goal A (x = 1.0) and claims it in one step;
    robot 1 (x = 0.5) is 0.5 m from A. Matching r0 -> B (x = 2.0), r1 -> A costs 0.8 + 0.5 =
    1.3 < 0.2 + 1.5: the team's matching gave A to robot 1."""
    env = empty_env(robots={"count": 2}, goals={"count": 2}, reward=reward)
    place(env, robots=[(1.2, 1.0, 0.0), (0.5, 1.0, 0.0)], goals=[(1.0, 1.0), (2.0, 1.0)])
    return step(env, MID, MID)


@pytest.mark.parametrize("unmatched", [None, 30.0])
def test_claiming_a_goal_the_matching_gave_another_robot(unmatched):
    nxt = _claim_on_a_line(goal_unmatched=unmatched)
    assert nxt["agents", "reached_goal"][0, :2, 0].tolist() == [True, False]
    expected = 100.0 if unmatched is None else unmatched
    assert nxt["agents", "reward"][0, 0, 0].item() == pytest.approx(expected)
    assert nxt["agents", "reward_terms", "goal"][0, 0, 0].item() == pytest.approx(expected)


def test_claiming_the_matched_goal_keeps_the_goal_reward():
    # robot 1 far off to the right: now robot 0 -> A, robot 1 -> B is the matching
    env = empty_env(robots={"count": 2}, goals={"count": 2}, reward={"goal_unmatched": 30.0})
    place(env, robots=[(1.2, 1.0, 0.0), (2.5, 3.0, 0.0)], goals=[(1.0, 1.0), (2.0, 1.0)])
    nxt = step(env, MID, MID)
    assert nxt["agents", "reached_goal"][0, 0, 0].item()
    assert nxt["agents", "reward"][0, 0, 0].item() == pytest.approx(100.0)


@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
def test_goal_unmatched_must_be_finite(bad):
    with pytest.raises(ScenarioError, match="reward.goal_unmatched"):
        load_scenario("full", reward={"goal_unmatched": bad})


def test_motion_reward_matches_terms_by_hand():
    env = empty_env(reward={"terms": {"distance": {"weight": 1.0}, "heading": {"weight": 2.0}, "time": {"weight": 3.0}}})
    place(env, robots=[(1.0, 1.0, 0.0)], goals=[(3.0, 1.0)])
    r = step(env, MAX, MID)["agents", "reward"][0, 0, 0].item()
    d = 2.0 - 0.026
    assert r == pytest.approx(7 * 0.05 ** (d / 2.0) + 2.0 * 1.0 + 3.0 * -(0.1 / 60.0), abs=1e-5)


def test_custom_term_by_dotted_path(tmp_path, monkeypatch):
    (tmp_path / "myshaping.py").write_text(
        "import torch\n"
        "def alive(x, *, bonus=1.0):\n"
        "    return torch.full_like(x.time.unsqueeze(-1).expand_as(x.robot_active), bonus, dtype=torch.float32)\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    env = empty_env(reward={"terms": {"myshaping:alive": {"weight": 1.0, "bonus": 0.25}}})
    place(env, robots=[(1.0, 1.0, 0.0)], goals=[(3.0, 1.0)])
    nxt = step(env)
    assert nxt["agents", "reward"][0, 0, 0].item() == 0.25
    assert nxt["agents", "reward_terms", "myshaping:alive"][0, 0, 0].item() == 0.25


@pytest.mark.parametrize(
    "terms, match",
    [
        ({"nope": {"weight": 1.0}}, "unknown reward term"),
        ({"distance": {"weight": 1.0, "scael": 2}}, r"reward.terms.distance.scael"),
        ({"distance": {"scale": 2}}, r"reward.terms.distance.weight"),
        ({"distance": {"weight": "high"}}, r"weight must be a number"),
        ({"nomodule_xyz:fn": {"weight": 1.0}}, "cannot import"),
    ],
)
def test_bad_reward_config(terms, match):
    with pytest.raises(ScenarioError, match=match):
        make_env(load_scenario("single", reward={"terms": terms}))


@pytest.mark.parametrize("robots,goals", [(4, 4), (3, 5), (5, 3), (1, 4)])
def test_assign_goals_is_a_minimum_cost_matching(robots, goals):
    """Against scipy's Hungarian solver on random costs and masks: the same total cost over the
    driving robots and unclaimed goals, as many robots matched as can be, distinct goals."""
    from scipy.optimize import linear_sum_assignment

    gen = torch.Generator().manual_seed(robots * 10 + goals)
    B = 300
    cost = torch.rand(B, robots, goals, generator=gen) * 5
    rmask = torch.rand(B, robots, generator=gen) < 0.8
    gmask = torch.rand(B, goals, generator=gen) < 0.7
    goal, has = assign_goals(cost, rmask, gmask)
    for b in range(B):
        r_idx, g_idx = rmask[b].nonzero().squeeze(-1), gmask[b].nonzero().squeeze(-1)
        rows, cols = linear_sum_assignment(cost[b][r_idx][:, g_idx].numpy())
        assert int(has[b].sum()) == len(rows)
        mine = goal[b][has[b]]
        assert len(set(mine.tolist())) == len(mine) and bool(gmask[b][mine].all()) and not bool(has[b][~rmask[b]].any())
        ours = float(cost[b][has[b]].gather(-1, mine.unsqueeze(-1)).sum())
        assert ours == pytest.approx(float(cost[b][r_idx][:, g_idx][rows, cols].sum()), abs=1e-4)


def test_assigned_progress_follows_the_teams_allocation():
    """Two robots, two goals: robot 1 is nearest to both, but the best allocation sends robot 0
    to goal 1 (its nearest is goal 0, which robot 1 takes), so it earns progress towards goal 1."""
    prev = torch.tensor([[[1.0, 1.5], [0.5, 3.0]]])  # robot 0: 1.0 / 1.5, robot 1: 0.5 / 3.0
    now = torch.tensor([[[1.1, 1.4], [0.4, 3.0]]])
    x = inputs(prev_dist=prev, dist=now)
    assert assigned_progress_term(x)[0].tolist() == pytest.approx([10 * 0.1, 10 * 0.1])
    assert progress_term(inputs(prev_dist=prev, dist=now, target=torch.tensor([[0, 0]])))[0, 0].item() == pytest.approx(-1.0)
    parked = inputs(prev_dist=prev, dist=now, driving=torch.tensor([[True, False]]))
    assert assigned_progress_term(parked)[0].tolist() == pytest.approx([-1.0, 0.0])  # robot 0 alone: goal 0
    taken = inputs(prev_dist=prev, dist=now, claimable=torch.tensor([[False, True]]), driving=torch.tensor([[True, True]]))
    assert assigned_progress_term(taken)[0].tolist() == pytest.approx([1.0, 0.0])  # one goal left: robot 0's
