"""Stall recovery (``robots.stall_recovery``): a robot that stopped making way turns in place."""

import math

import numpy as np
import pytest
import torch
from conftest import MID, empty_env, place, step

from mrta.envs import recovery
from mrta.envs.recovery import StallRecovery, open_side
from mrta.envs.scenario import ScenarioError, load_scenario


def scans(left: float, right: float) -> torch.Tensor:
    """``[1, 2, 8]`` pooled scans (bearings counter-clockwise from ahead) reading ``left`` on the
    left half and ``right`` on the right, 1 m ahead and behind."""
    one = torch.tensor([1.0, left, left, left, 1.0, right, right, right])
    return one.expand(1, 2, 8)


def test_open_side_is_the_half_of_the_scan_with_more_room():
    assert open_side(scans(3.0, 1.0))[0].tolist() == [1.0, 1.0]
    assert open_side(scans(1.0, 3.0))[0].tolist() == [-1.0, -1.0]


def test_a_stalled_robot_turns_for_the_recovery_time_then_the_policy_drives_again():
    rec = StallRecovery(1, 2, seconds=0.5, turn_rate=0.9, dt=0.1, device="cpu")
    rec.reset(torch.tensor([0]), torch.zeros(1, 2, 2))
    v, w = torch.full((1, 2), 0.2), torch.full((1, 2), -0.3)
    driving = torch.tensor([[True, True]])
    out = []
    for t in range(50):
        pos = torch.tensor([[[0.0, 0.0], [0.05 * (t + 1), 0.0]]])  # robot 0 stays, robot 1 makes way
        out.append(rec(v, w, pos, driving, scans(1.0, 3.0)))
    cmds = [(round(float(a[0, 0]), 3), round(float(b[0, 0]), 3)) for a, b in out]
    stalled = round(recovery.STALL_SECONDS / 0.1)  # the 20th step without moving starts the turn
    assert cmds[: stalled - 1] == [(0.2, -0.3)] * (stalled - 1)
    assert cmds[stalled - 1 : stalled + 4] == [(0.0, -0.9)] * 5  # 0.5 s to the right: more room there
    again = stalled + 4 + stalled - 1  # the policy drives for another stall time after the turn
    assert cmds[stalled + 4 : again] == [(0.2, -0.3)] * (stalled - 1)
    assert cmds[again : again + 5] == [(0.0, -0.9)] * 5  # still stuck: another turn
    assert all(float(a[0, 1]) == pytest.approx(0.2) and float(b[0, 1]) == pytest.approx(-0.3) for a, b in out)  # untouched
    parked = StallRecovery(1, 2, seconds=0.5, turn_rate=0.9, dt=0.1, device="cpu")
    for _ in range(30):
        a, b = parked(v, w, torch.zeros(1, 2, 2), torch.tensor([[False, False]]), scans(1.0, 3.0))
    assert a.tolist() == v.tolist() and b.tolist() == w.tolist()  # a robot not driving never turns


def test_a_reset_starts_the_stall_count_afresh():
    rec = StallRecovery(2, 1, seconds=0.5, turn_rate=0.9, dt=0.1, device="cpu")
    v, w, still, driving = torch.full((2, 1), 0.2), torch.zeros(2, 1), torch.zeros(2, 1, 2), torch.ones(2, 1, dtype=torch.bool)
    for _ in range(19):
        rec(v, w, still, driving, scans(3.0, 1.0)[:, :1].expand(2, 1, 8))
    rec.reset(torch.tensor([1]), torch.zeros(1, 1, 2))
    a, b = rec(v, w, still, driving, scans(3.0, 1.0)[:, :1].expand(2, 1, 8))
    assert a[:, 0].tolist() == [0.0, pytest.approx(0.2)] and b[:, 0].tolist() == [pytest.approx(0.9), 0.0]


def test_env_turns_a_stalled_robot_in_place_towards_open_space():
    env = empty_env(robots={"stall_recovery": 0.5})
    place(env, robots=[(2.5, 1.0, 0.0)], goals=[(4.5, 4.5)])  # the wall 1 m to its right, 4 m to its left
    yaws = [float(step(env, MID, MID)["agents", "observation", "goals"][0, 0, 0, 1, 0]) for _ in range(30)]
    turned = np.diff(np.unwrap(yaws))  # the goal's bearing moves against the robot's turn
    stalled = round(recovery.STALL_SECONDS / env.spec.episode.control_period)
    assert np.allclose(turned[: stalled - 2], 0.0, atol=1e-6)
    turn = 0.5 * env.spec.robots.max_angular_speed * env.spec.episode.control_period
    assert np.allclose(turned[stalled - 2 : stalled + 3], -turn, atol=1e-4)  # counter-clockwise, 0.5 s
    assert np.allclose(turned[stalled + 3 :], 0.0, atol=1e-6)


def test_bad_stall_recovery_is_refused():
    with pytest.raises(ScenarioError, match="robots.stall_recovery must be null or a turn time > 0"):
        load_scenario("full", robots={"stall_recovery": 0.0})
    with pytest.raises(ScenarioError, match="robots.stall_recovery"):
        load_scenario("full", robots={"stall_recovery": math.inf})
