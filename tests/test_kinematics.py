import math

import pytest
import torch
from conftest import MAX, MID, empty_env, place, step


def test_straight_line_at_full_speed():
    env = empty_env()
    place(env, robots=[(1.0, 1.0, 0.0)], goals=[(4.5, 4.5)])
    for _ in range(20):
        step(env, MAX, MID)
    x, y = env.world.robot_pos[0, 0].tolist()
    assert x == pytest.approx(1.0 + 0.26 * 0.1 * 20, abs=1e-5)
    assert y == pytest.approx(1.0, abs=1e-6)


def test_backwards_and_heading():
    env = empty_env()
    place(env, robots=[(2.5, 2.5, math.pi / 2)], goals=[(4.5, 4.5)])
    for _ in range(10):
        step(env, 0, MID)  # bin 0 maps to -1: full speed backwards
    x, y = env.world.robot_pos[0, 0].tolist()
    assert x == pytest.approx(2.5, abs=1e-5)
    assert y == pytest.approx(2.5 - 0.26, abs=1e-5)


def test_turning_in_place():
    env = empty_env()
    place(env, robots=[(2.5, 2.5, 0.0)], goals=[(4.5, 4.5)])
    for _ in range(5):
        step(env, MID, MAX)
    assert env.world.robot_pos[0, 0].tolist() == pytest.approx([2.5, 2.5], abs=1e-6)
    assert env.world.robot_yaw[0, 0].item() == pytest.approx(1.82 * 0.5, abs=1e-5)


def test_arc_matches_unicycle_closed_form():
    env = empty_env(episode={"substeps": 8})
    place(env, robots=[(2.5, 1.5, 0.0)], goals=[(4.5, 4.5)])
    v, w, n = 0.26 * 0.5, 1.82 * 0.25, 30  # bins 12 and 10: +0.5 and +0.25
    for _ in range(n):
        step(env, 12, 10)
    t = n * 0.1
    # exact circular arc of radius v / w
    x = 2.5 + v / w * math.sin(w * t)
    y = 1.5 + v / w * (1 - math.cos(w * t))
    assert env.world.robot_pos[0, 0].tolist() == pytest.approx([x, y], abs=1e-4)


def test_action_bins_map_to_unit_interval():
    from mrta.envs import action_to_unit

    u = action_to_unit(torch.arange(17))
    assert u[0] == -1 and u[8] == 0 and u[16] == 1
    assert torch.allclose(u[1:] - u[:-1], torch.full((16,), 0.125))


@pytest.mark.parametrize(
    "bad, match",
    [
        (lambda td: td.set(("agents", "action", "linear"), td["agents", "action", "linear"].float()), "dtype"),
        (lambda td: td.set(("agents", "action", "angular"), td["agents", "action", "angular"] + 17), r"\[0, 16\]"),
        (lambda td: td.set(("agents", "action", "linear"), td["agents", "action", "linear"] * 0 - 1), r"\[0, 16\]"),
    ],
)
def test_bad_actions_are_rejected(bad, match):
    from conftest import act

    env = empty_env()
    td = act(env, MID, MID)
    bad(td)
    with pytest.raises(ValueError, match=match):
        env.step(td)


def test_wrong_action_shape_is_rejected():
    env = empty_env()
    td = env.reset()
    td["agents", "action", "linear"] = torch.zeros(1, 4, 2, dtype=torch.int64)
    td["agents", "action", "angular"] = torch.zeros(1, 4, dtype=torch.int64)
    with pytest.raises((ValueError, RuntimeError)):
        env.step(td)
