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
    with pytest.raises(ValueError, match=r"must have shape \[1, 4\], got \[1, 4, 2\]"):
        env.step(td)


@pytest.mark.parametrize("motion", ["bounce", "waypoints"])
def test_physics_steps_only_used_slots(motion):
    """The torch backend steps the robot, obstacle and mover slots up to the last used one: the
    used slots move, collide and bounce as the sub-step over every slot makes them, the unused
    slots keep their state."""
    from mrta.envs import make_env
    from mrta.envs.physics import substep

    env = make_env("full", num_envs=6, sim={"compile": False}, robots={"count": 2},
                   static_obstacles={"circles": 3, "boxes": 2, "circle_slots": 6, "box_slots": 6},
                   moving_obstacles={"count": 1, "slots": 3, "motion": motion})
    env.reset()
    w = env.world
    assert w.spec.substeps == 1
    gen = torch.Generator().manual_seed(0)
    hits = 0
    for _ in range(150):
        acting = w.robot_active & ~w.robot_done
        v = torch.where(acting, 0.26, 0.0)  # full speed: into things within the 15 s
        om = torch.where(acting, (torch.rand(6, w.R, generator=gen) - 0.5), 0.0)
        before_pos, before_yaw = w.robot_pos.clone(), w.robot_yaw.clone()
        before_mov = [t.clone() for t in (w.mov_pos, w.mov_vel, w.mov_target)]
        draws = w.generator.get_state()
        fresh = w.fresh_targets() if motion == "waypoints" else w.mov_target
        w.generator.set_state(draws)  # the backend draws the same targets
        pos, yaw, movers, hit = substep(before_pos, before_yaw, v=v, w=om, moving=acting.clone(),
                                        robot_active=w.robot_active, robot_done=w.robot_done,
                                        robot_radius=w.spec.robots.radius, movers=w.moving_discs(), fresh_target=fresh,
                                        statics=w.static_shapes(), dt=w.spec.episode.control_period,
                                        waypoints=motion == "waypoints")
        moving, collided = w.backend.integrate(v, om, acting)
        assert torch.equal(collided, hit) and torch.equal(moving, acting & ~hit)
        torch.testing.assert_close(w.robot_pos[:, :2], pos[:, :2], rtol=0, atol=1e-6)
        torch.testing.assert_close(w.robot_yaw[:, :2], yaw[:, :2], rtol=0, atol=1e-6)
        for now, ref, before in zip((w.mov_pos, w.mov_vel, w.mov_target), (movers.pos, movers.vel, movers.target),
                                    before_mov, strict=True):
            torch.testing.assert_close(now[:, :1], ref[:, :1], rtol=0, atol=1e-6)
            assert torch.equal(now[:, 1:], before[:, 1:])  # unused mover slots keep their state
        assert torch.equal(w.robot_pos[:, 2:], before_pos[:, 2:]) and torch.equal(w.robot_yaw[:, 2:], before_yaw[:, 2:])
        assert w.circ_pos.shape[1] == 6 and w.box_pos.shape[1] == 6  # slots beyond the used ones
        hits += int(hit.sum())
    assert hits > 0  # the comparison covered contacts too
